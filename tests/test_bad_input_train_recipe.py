"""The train recipe's config checked up front (acvg_rl.training.config_check): every mistake one line
naming the key, the value and what is allowed, before any data is built or any model made.

Most cases call `validate_config` on the composed hydra config; two run the real recipe to prove the
one-line `error:` exit with nothing built."""

from __future__ import annotations

import hashlib
import os
import pathlib
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from acvg_rl.training.checkpoint import save_checkpoint
from acvg_rl.training.config_check import ConfigError, validate_config

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "train_acvg.py"


def config(*overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose("train", overrides=list(overrides))


def config_error(*overrides: str) -> str:
    with pytest.raises(ConfigError) as e:
        validate_config(config(*overrides))
    message = str(e.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("overrides", [
    [], ["preset=debug"], ["preset=paper"], ["model=mcnet"], ["model=vanet"], ["model=acvg_fa"], ["model=acpnet"],
    ["data=built", "data.path=/some/dataset"], ["data=roam", "data.path=/some/roam"],
    ["data=npz", "data.path=/x"], ["data=png_csv", "data.path=/x"], ["device=cpu"], ["precision=fp32"],
    ["phases.only=actor"], ["optim.grad_clip=1.0"], ["eval.max_windows=3"],
])
def test_the_shipped_configs_pass(overrides):
    validate_config(config(*overrides))


@pytest.mark.parametrize("override,key", [
    ("batch_size=0", "batch_size"), ("batch_size=-3", "batch_size"), ("batch_size=abc", "batch_size"),
    ("data.image_size=60", "data.image_size"), ("data.image_size=0", "data.image_size"),
    ("data.image_size=4096", "data.image_size"), ("model.name=resnet", "model.name"),
    ("model.name=copy_last", "model.name"), ("optim.lr=-0.001", "optim.lr"), ("optim.lr=0", "optim.lr"),
    ("optim.betas=[0.5]", "optim.betas"), ("optim.betas=[0.5,1.5]", "optim.betas"),
    ("context=0", "context"), ("horizon=-1", "horizon"), ("horizon=0", "horizon"), ("test_horizon=0", "test_horizon"),
    ("precision=fp16", "precision"), ("device=tpu", "device"), ("device=cuda:99", "device"),
    ("num_threads=0", "num_threads"), ("checkpoint_every=0", "checkpoint_every"), ("log_every=-1", "log_every"),
    ("keep_checkpoints=0", "keep_checkpoints"), ("phases.only=warmup", "phases.only"),
    ("phases.generator.iterations=-1", "phases.generator.iterations"),
    ("eval.batch_size=0", "eval.batch_size"), ("eval.split=val", "eval.split"),
    ("eval.references=[acvg]", "eval.references"), ("eval.stride=0", "eval.stride"),
    ("eval.noise.sigma=-0.2", "eval.noise.sigma"), ("eval.interval.factor=-1", "eval.interval.factor"),
    ("teacher_forcing=1.5", "teacher_forcing"), ("+teacher_forcing.warmup=1.0", "teacher_forcing"),
    ("loss.reduction=median", "loss.reduction"), ("optim.schedule=linear", "optim.schedule"),
    ("loss.step_weighting=log", "loss.step_weighting"), ("loss.gdl_weight=-1", "loss.gdl_weight"),
    ("optim.warmup_steps=-1", "optim.warmup_steps"), ("health_every=-1", "health_every"),
    ("phases.epoch_unit=frames", "phases.epoch_unit"), ("channels_last=maybe", "channels_last"),
    ("loss.separate_gradients=2", "loss.separate_gradients"),
    ("loss.actor_through_generator=maybe", "loss.actor_through_generator"),
    ("optim.actor_lr=0", "optim.actor_lr"), ("optim.actor_lr=fast", "optim.actor_lr"),
    ("data.frame_stride=0", "data.frame_stride"), ("data.frame_stride=-1", "data.frame_stride"),
    ("data.clip_length=0", "data.clip_length"), ("data.clip_gap=-20", "data.clip_gap"),
    ("data.num_train_frames=0", "data.num_train_frames"), ("data.action_noise=-1", "data.action_noise"),
    ("loss.adversarial_weight=-1", "loss.adversarial_weight"), ("resume=maybe", "resume"),
    ("loss.input_action_noise_on=actor", "loss.input_action_noise_on"),
    ("+model.kwargs.widthz=[8]", "model.kwargs.widthz"), ("model.kwargs.widths=[0,8,8]", "model.kwargs.widths"),
])
def test_a_bad_value_names_key_value_and_what_is_allowed(override, key):
    message = config_error(override)
    value = override.split("=", 1)[1]
    assert message.startswith(f"config {key}=") and "expected" in message
    assert value.strip("[]").split(",")[0] in message


@pytest.mark.parametrize("overrides,expected", [
    (["model.kwargs.output_mode=sigmoid"], "output_mode must be one of ('tanh', 'residual', 'warp'), got 'sigmoid'"),
    (["+model.kwargs.warp_interpolation=nearest"], "warp interpolation must be one of ('bilinear', 'bicubic')"),
    (["+model.kwargs.warp_compose=true", "model.kwargs.output_mode=tanh"], "warp_compose needs output_mode='warp'"),
    (["model.kwargs.activation=swish"], "swish"),
    (["+model.kwargs.conv_init=orthogonal"], "conv_init must be one of ('xavier', 'kaiming'), got 'orthogonal'"),
    (["+model.kwargs.stochastic_channels=-1"], "stochastic_channels must be >= 0, got -1"),
])
def test_a_value_the_networks_refuse_is_one_line_naming_model_kwargs(overrides, expected):
    """Checked by building the networks on the meta device, before any data is built."""
    message = config_error(*overrides)
    assert message.startswith("config model.kwargs: ") and expected in message


@pytest.mark.parametrize("overrides,expected", [
    (["loss.discriminator_kind=pixel"], "config loss.discriminator_kind='pixel': expected one of"),
    (["loss.discriminator_kind=patch", "+loss.patch_discriminator.kernel_sizes=[3,3]"],
     "config loss.patch_discriminator: "),
    (["loss.discriminator_kind=patch", "loss.patch_discriminator.scales=0"], "one width and one scale"),
    (["+loss.discriminator.depth=3"], "config loss.discriminator: "),
    (["loss.feature_matching_weight=-1"], "config loss.feature_matching_weight=-1"),
    (["loss.kl_weight=nan"], "config loss.kl_weight=nan"),
])
def test_a_discriminator_or_loss_weight_that_cannot_run_is_one_line(overrides, expected):
    assert expected in config_error(*overrides)


def test_cuda_without_a_cuda_device_is_refused():
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert "torch sees none" in config_error("device=cuda")


@pytest.mark.parametrize("data", ["roam", "built", "npz", "png_csv"])
def test_a_data_source_without_its_path_names_data_path(data):
    assert "data.path is not set" in config_error(f"data={data}")


def test_clips_shorter_than_a_window_are_refused():
    message = config_error("data.clip_length=12", "context=5", "horizon=10")
    assert "data.clip_length=12" in message and "15 frames" in message


def test_both_phase_lengths_null_is_refused():
    assert "phases.actor" in config_error("phases.actor.iterations=null", "phases.actor.epochs=null")


# --------------------------------------------------------------------------- init_checkpoint


class _Touch:
    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return pathlib.Path.touch, (pathlib.Path(self.path),)


def _with_digest(path: Path) -> Path:
    path.with_name(path.name + ".sha256").write_text(hashlib.sha256(path.read_bytes()).hexdigest())
    return path


def test_a_missing_init_checkpoint_is_called_missing(tmp_path):
    message = config_error(f"init_checkpoint={tmp_path}/nope.pt")
    assert "nope.pt" in message and "existing checkpoint file" in message and "sha256" not in message


def test_a_malicious_init_checkpoint_is_refused_and_never_runs(tmp_path):
    sentinel = tmp_path / "it_ran"
    evil = tmp_path / "evil.pt"
    torch.save({"model": {}, "payload": _Touch(sentinel)}, evil)
    message = config_error(f"init_checkpoint={_with_digest(evil)}")
    assert "init_checkpoint" in message and "evil.pt" in message and "weights_only" in message
    assert not sentinel.exists()


def test_an_init_checkpoint_without_digest_or_weights_is_refused(tmp_path):
    bare = tmp_path / "bare.pt"
    torch.save({"model": {}}, bare)
    assert "bare.pt.sha256" in config_error(f"init_checkpoint={bare}")
    no_model = tmp_path / "weights.pt"
    torch.save({"step": 3}, no_model)
    assert "no 'model' weights" in config_error(f"init_checkpoint={_with_digest(no_model)}")


def test_a_real_checkpoint_passes(tmp_path):
    model = torch.nn.Linear(2, 2)
    path = save_checkpoint(tmp_path / "ckpt", {"model": model.state_dict(), "step": 1})
    validate_config(config(f"init_checkpoint={path}"))


# --------------------------------------------------------------------------- the real recipe


@pytest.mark.parametrize("override,expected", [("batch_size=0", "error: config batch_size=0: expected"),
                                               ("data=roam", "error: config data.path is not set")])
def test_the_recipe_exits_with_one_line_and_builds_nothing(tmp_path, override, expected):
    env = {**os.environ, "ACVG_DATA_DIR": str(tmp_path / "datasets"), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(RECIPE), "preset=debug", f"run_dir={tmp_path}/run", override],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()] and proc.stderr.startswith(expected), proc.stderr
    assert not (tmp_path / "datasets").exists()
    run = tmp_path / "run"  # hydra itself writes .hydra/ and its log there first; nothing else
    assert not run.exists() or {p.name for p in run.iterdir()} <= {".hydra", "train_acvg.log"}

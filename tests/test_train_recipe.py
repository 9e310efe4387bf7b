"""recipes/train_acvg.py end to end (debug preset): the run folder, SIGKILL + resume equivalence,
two-process data parallel training, and a baseline."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from acvg_rl.data.dataset import action_autoregression, action_statistics, load_storage
from synthetic import build_panning_dataset

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "train_acvg.py"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return build_panning_dataset(tmp_path_factory.mktemp("data") / "panning")


def _args(dataset, run_dir, *extra):
    return ["preset=debug", "data=built", f"data.path={dataset}", "data.image_size=32", f"run_dir={run_dir}",
            "num_threads=1", *extra]


def _env(tmp_path):
    return {**os.environ, "ACVG_DATA_DIR": str(tmp_path / "datasets"), "OMP_NUM_THREADS": "1"}


def _train(dataset, run_dir, *extra, tmp_path, check=True):
    proc = subprocess.run([sys.executable, str(RECIPE), *_args(dataset, run_dir, *extra)], cwd=ROOT,
                          env=_env(tmp_path), capture_output=True, text=True, timeout=600)
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _scalars(run_dir, name):
    """{step: value} from a torchrl CSV log; a step logged twice (before a kill and after the resume)
    keeps its last value."""
    path = Path(run_dir) / "logs" / "scalars" / f"{name}.csv"
    with open(path) as f:
        return {int(step): float(value) for step, value in csv.reader(f)}


def test_debug_run_writes_the_run_folder(dataset, tmp_path):
    run = tmp_path / "run"
    proc = _train(dataset, run, tmp_path=tmp_path)
    for name in ("config.yaml", "model.pt", "eval.json", "run.rrd", "metrics_per_frame.png", "example.png",
                 "results.md", "per_frame.csv", "action_effect.png", "ablation_interval.png", "ablation_noise.png"):
        assert (run / name).exists(), name
    assert list((run / "checkpoints").glob("ckpt_*.pt"))
    for phase in ("generator", "actor", "dual"):
        assert _scalars(run, f"{phase}/loss_model")
    assert "copy_last" in proc.stdout and "held-out test split" in proc.stdout
    assert "acvg action effect (PSNR)" in proc.stdout
    psnr_effect = json.loads((run / "eval.json").read_text())["action_effect"]["acvg"]["metrics"]["psnr"]
    # the share is printed only where the oracle gap's interval excludes 0 (a debug run's rarely does)
    expected = "its actor wins" if psnr_effect["gap_ci95"][0] > 0 else "the actor's share of it is undefined"
    assert expected in proc.stdout
    state = torch.load(sorted((run / "checkpoints").glob("ckpt_*.pt"))[-1], weights_only=True)
    assert state["phase"] == "done"
    # the debug preset standardizes actions: the saved generator carries the training split's statistics
    mean, std = action_statistics(load_storage(dataset, "train"))
    weights = torch.load(run / "model.pt", weights_only=True)["model"]
    torch.testing.assert_close(weights["generator.action_mean"], mean)
    torch.testing.assert_close(weights["generator.action_std"], std)
    # and its actor the linear predictor from the last 3 (= context) actions, fitted on the train split
    weight, bias = action_autoregression(load_storage(dataset, "train"), 3)
    torch.testing.assert_close(weights["actor.ar_weight"], weight)
    torch.testing.assert_close(weights["actor.ar_bias"], bias)
    assert not torch.equal(weight[:, 4:], torch.eye(2))  # fitted, not the hold it starts as


def test_sigkill_mid_phase_then_resume_equals_uninterrupted(dataset, tmp_path):
    extra = ("phases.generator.iterations=40", "phases.actor.iterations=4", "phases.dual.iterations=4",
             "checkpoint_every=10", "eval.enabled=false", "record.enabled=false")
    full = tmp_path / "full"
    _train(dataset, full, *extra, tmp_path=tmp_path)

    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, str(RECIPE), *_args(dataset, killed, *extra)], cwd=ROOT,
                            env=_env(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    first = killed / "checkpoints" / "ckpt_00000000.pt.sha256"  # written at step 10 of the generator phase
    while not first.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed mid-phase"
    state = torch.load(sorted((killed / "checkpoints").glob("ckpt_*.pt"))[-1], weights_only=True)
    assert state["phase"] == "generator" and state["step"] < 40  # killed mid-phase

    out = _train(dataset, killed, *extra, "resume=true", tmp_path=tmp_path)
    assert "resumed from" in out.stdout
    for phase in ("generator", "actor", "dual"):
        assert _scalars(killed, f"{phase}/loss_model") == _scalars(full, f"{phase}/loss_model"), phase
    a = torch.load(full / "model.pt", weights_only=True)["model"]
    b = torch.load(killed / "model.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_two_process_data_parallel_replicas_stay_identical(dataset, tmp_path):
    run = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(RECIPE),
           *_args(dataset, run, "eval.enabled=false", "record.enabled=false")]
    proc = subprocess.run(cmd, cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    checkpoints = sorted((run / "checkpoints").glob("ckpt_*.pt"))
    assert checkpoints
    for path in checkpoints:
        state = torch.load(path, weights_only=True)
        assert state["world_size"] == 2
        assert len(set(state["replica_fingerprints"])) == 1  # identical weights on both ranks
        assert not torch.equal(state["rng"][0], state["rng"][1])  # each rank samples its own windows


def test_a_baseline_without_actor_trains_phase_one_only(dataset, tmp_path):
    run = tmp_path / "mcnet"
    proc = _train(dataset, run, "model=mcnet", "record.enabled=false", tmp_path=tmp_path)
    assert _scalars(run, "generator/loss_model")
    assert not (run / "logs" / "scalars" / "actor").exists()
    assert "mcnet" in proc.stdout


def test_bad_data_path_is_one_line_error(tmp_path):
    proc = subprocess.run([sys.executable, str(RECIPE), "preset=debug", "data=built", f"data.path={tmp_path}/nope",
                           f"run_dir={tmp_path}/run"], cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr and "not a built dataset" in proc.stderr


def test_one_phase_alone_from_the_previous_phase_checkpoint(dataset, tmp_path):
    first = tmp_path / "gen"
    _train(dataset, first, "phases.only=generator", "eval.enabled=false", "record.enabled=false", tmp_path=tmp_path)
    init = sorted((first / "checkpoints").glob("ckpt_*.pt"))[-1]
    start = torch.load(init, weights_only=True)["model"]
    second = tmp_path / "actor"
    _train(dataset, second, "phases.only=actor", f"init_checkpoint={init}", "eval.enabled=false",
           "record.enabled=false", tmp_path=tmp_path)
    assert _scalars(second, "actor/loss_action") and not (second / "logs" / "scalars" / "generator").exists()
    end = torch.load(second / "model.pt", weights_only=True)["model"]
    generator = [k for k in start if k.startswith("generator.")]
    actor = [k for k in start if k.startswith("actor.")]
    assert generator and actor
    assert all(torch.equal(start[k], end[k]) for k in generator)  # frozen in the actor phase
    assert any(not torch.equal(start[k], end[k]) for k in actor)


def test_embedded_default_data_builds_and_trains(tmp_path):
    """The default data path: EgoCorridor recorded with its controller, built once, then trained on."""
    run = tmp_path / "embedded"
    proc = subprocess.run([sys.executable, str(RECIPE), "preset=debug", f"run_dir={run}", "num_threads=1",
                           "record.enabled=false"], cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    built = list((tmp_path / "datasets").iterdir())
    assert len(built) == 1 and (built[0] / "metadata.json").exists()
    import json

    metadata = json.loads((built[0] / "metadata.json").read_text())
    assert metadata["source"] == "gym:acvg_rl/EgoCorridor-v0" and metadata["image_size"] == [32, 32]
    report = json.loads((run / "eval.json").read_text())
    assert set(report["results"]) == {"acvg", "copy_last", "linear"}

"""Resume equivalence (in-process crash), NaN detection, and the phase a run resumes in."""

import math

import pytest
import torch

from acvg_rl.training.checkpoint import list_checkpoints
from acvg_rl.training.trainer import Trainer, TrainingDiverged
from training_helpers import batch_sampler, tiny_discriminator, tiny_world_model, trainer_config


def _trainer(tmp_path, sample=None):
    torch.manual_seed(123)
    return Trainer(tiny_world_model(), tiny_discriminator(), sample or batch_sampler(), trainer_config(), tmp_path)


def _losses(history):
    return {(r["phase"], r["step"]): r["loss_model"] for r in history}


class Crash(Exception):
    pass


def test_resumed_run_continues_exactly_as_an_uninterrupted_one(tmp_path):
    full = _trainer(tmp_path / "full")
    full.run()

    base = batch_sampler()
    calls = {"n": 0}

    def crashing_sample():
        calls["n"] += 1
        if calls["n"] == 5:  # phase 2 (actor), step 2: its last checkpoint was the end of phase 1
            raise Crash
        return base()

    crashed = _trainer(tmp_path / "crashed", crashing_sample)
    with pytest.raises(Crash):
        crashed.run()
    resumed = _trainer(tmp_path / "crashed")  # fresh weights and RNG: everything must come from the checkpoint
    assert resumed.resume()
    assert (resumed.phase, resumed.step) == ("actor", 0)
    resumed.run()
    expected = _losses(full.history)
    got = _losses(resumed.history)
    assert set(got) == {k for k in expected if k[0] != "generator"}
    for key, value in got.items():
        assert value == expected[key], key
    for k, v in full.world_model.state_dict().items():
        assert torch.equal(v, resumed.world_model.state_dict()[k]), k


def test_resume_mid_phase_restores_optimizer_and_rng(tmp_path):
    full = _trainer(tmp_path / "full")
    full.run()
    crashed = _trainer(tmp_path / "crashed", batch_sampler())
    crashed.config.steps = dict(full.config.steps)
    # stop after the step-2 checkpoint of phase 1 by crashing on the 3rd sample
    base, calls = batch_sampler(), {"n": 0}

    def sample():
        calls["n"] += 1
        if calls["n"] == 3:
            raise Crash
        return base()

    crashed.sample = sample
    with pytest.raises(Crash):
        crashed.run()
    resumed = _trainer(tmp_path / "crashed")
    resumed.resume()
    assert (resumed.phase, resumed.step) == ("generator", 2)
    resumed.run()
    expected, got = _losses(full.history), _losses(resumed.history)
    assert got and all(got[k] == expected[k] for k in got)


def test_nan_loss_stops_with_a_clear_message_and_keeps_the_last_checkpoint(tmp_path):
    base, calls = batch_sampler(), {"n": 0}

    def sample():
        calls["n"] += 1
        batch = base()
        if calls["n"] == 3:
            batch["frame"][:] = math.nan
        return batch

    trainer = _trainer(tmp_path, sample)
    with pytest.raises(TrainingDiverged, match="not finite.*ckpt_00000000.pt"):
        trainer.run()
    assert [p.name for p in list_checkpoints(tmp_path)] == ["ckpt_00000000.pt"]  # the step-2 checkpoint only

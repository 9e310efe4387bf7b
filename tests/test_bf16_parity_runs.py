"""bf16_parity.py scores a finished run again only when it is the run asked for: same seed, length and preset."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bf16_parity import stale_reason, train  # noqa: E402


def _finished_run(tmp_path: Path, **changes) -> Path:
    preset = OmegaConf.load(ROOT / "configs" / "preset" / "cpu.yaml")
    config = OmegaConf.create({"seed": 0, "horizon": preset.horizon, "phases": {"generator": {"iterations": 300}},
                               "model": {"kwargs": OmegaConf.to_container(preset.model.kwargs)}})
    for key, value in changes.items():
        OmegaConf.update(config, key, value)
    run = tmp_path / "seed0_fp32"
    run.mkdir()
    OmegaConf.save(config, run / "config.yaml")
    (run / "model.pt").write_bytes(b"")
    return run


def test_a_run_of_the_current_preset_is_reused(tmp_path):
    run = _finished_run(tmp_path)
    assert stale_reason(run, 0, 300) is None
    train(run, 0, 300, [])  # returns without training


@pytest.mark.parametrize("changes, seed, expected", [
    ({"model.kwargs.widths": [8, 16, 32]}, 0, "model.kwargs.widths"),
    ({"horizon": 10}, 0, "horizon 10"),
    ({}, 1, "seed 0"),
])
def test_a_run_of_another_setup_is_refused_not_scored(tmp_path, changes, seed, expected):
    run = _finished_run(tmp_path, **changes)
    assert expected in stale_reason(run, seed, 300)
    with pytest.raises(SystemExit, match="another setup"):
        train(run, seed, 300, [])
    assert (run / "model.pt").exists()  # nothing of it removed

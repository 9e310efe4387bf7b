"""recipes/control.py on bad input: every config mistake one line naming the key, the value and what is allowed
(acvg_rl.control.config_check), the task's env parameters checked by its constructor before any episode, and an
output folder it does not own refused; nothing outside its own output folder ever changes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from acvg_rl.config_rules import ConfigError
from acvg_rl.control.config_check import validate_control_config
from acvg_rl.evaluation.loading import save_run_model
from acvg_rl.reporting.output_folder import MANIFEST
from acvg_rl.world_model import build_world_model
from tree_snapshot import snapshot

ROOT = Path(__file__).resolve().parents[1]
CONTROL = ROOT / "recipes" / "control.py"
DEBUG = {"widths": [8, 8, 16], "convlstm_channels": 16, "output_mode": "residual"}


def config(*overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose("control", overrides=list(overrides))


def config_error(tmp_path: Path, *overrides: str) -> str:
    with pytest.raises(ConfigError) as e:
        validate_control_config(config(f"out={tmp_path / 'out'}", *overrides))
    message = str(e.value)
    assert "\n" not in message and message.startswith("config ")
    return message


def control(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CONTROL), "progress=false", *args], cwd=ROOT,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=300)


def one_line_error(proc: subprocess.CompletedProcess, *expected: str) -> str:
    err = proc.stderr.strip()
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in err and len(err.splitlines()) == 1 and err.startswith("error: "), err
    for text in expected:
        assert text in err, err
    return err


@pytest.mark.parametrize("overrides", [[], ["task=turn_goal"], ["planners=[cem,mppi]"], ["image_size=32"]])
def test_the_shipped_configs_pass(tmp_path, overrides):
    validate_control_config(config(f"out={tmp_path / 'out'}", *overrides))


@pytest.mark.parametrize("override,expected", [
    ("episodes=1000000000000", "episodes=1000000000000: expected an integer in [1, 10000]"),
    ("episodes=0", "episodes=0"),
    ("seed=-1", "seed=-1: expected an integer in [0, 2147483647]"),
    ("image_size=100000", "image_size=100000: expected null or a multiple of 8 in [8, 256]"),
    ("image_size=60", "image_size=60"),
    ("num_threads=0", "num_threads=0"),
    ("mpc.context=1", "mpc.context=1: expected an integer >= 2"),
    ("mpc.horizon=100000", "mpc.horizon=100000: expected an integer in [1, 100]"),
    ("mpc.candidates=100000000", "mpc.candidates=100000000: expected an integer in [1, 1024]"),
    ("mpc.optim_steps=1000000", "mpc.optim_steps=1000000: expected an integer in [0, 100]"),
    ("mpc.optim_steps=0", "mpc.optim_steps=0: expected at least 1, or 0 with mpc.priors=[actor] only"),
    ("mpc.top_k=9", "mpc.top_k=9: expected at most mpc.candidates=8"),
    ("mpc.temperature=nan", "mpc.temperature=nan: expected a number in (0, 1000]"),
    ("mpc.warm_start=every", "mpc.warm_start='every': expected one of"),
    ("mpc.speed_weight=inf", "mpc.speed_weight=inf: expected a finite number"),
    ("score.pool=100000", "score.pool=100000: expected an integer in [1, 64]"),
    ("score.floor_rows=2", "score.floor_rows=2"),
    ("action_normalizers=[0,1]", "action_normalizers=[0, 1]: expected null or a list of 2 items, each a number > 0"),
    ("planners=[ilqr]", "planners=['ilqr']: expected a list of cem, mppi"),
    ("references=[oracle]", "references=['oracle']"),
    ("precision=fp16", "precision=fp16: expected fp32, auto or bf16"),
    ("record.episode=20", "record.episode=20: expected an integer in [0, 19]"),
    ("device=tpu", "device='tpu'"),
    ("overwrite=1", "overwrite=1: expected true or false"),
    ("task.id=CartPole-v1", "task.id='CartPole-v1': expected one of acvg_rl/EgoCorridorGoal-v0"),
    ("task.goal_distance=inf", "task.goal_distance=inf: expected a finite number"),
    ("task.goal_distance=1e9", "config task (acvg_rl/EgoCorridorGoal-v0): goal_distance must be a finite number in "
                               "(0, 30], got 1000000000.0"),
    ("task.spawn_offset=1e9", "spawn_offset must be a finite number in [0, 30]"),
    ("task.num_pedestrians=100000000", "num_pedestrians must be an integer in [0, 50], got 100000000"),
    ("+task.robot_radius=-1", "robot_radius must be a finite number in [0.01, 0.45], got -1"),
    ("+task.dt=1e9", "dt must be a finite number in (0, 1]"),
    ("task.max_steps=1000000000000", "max_steps must be an integer in [1, 100000]"),
    ("+task.foo=1", "got an unexpected keyword argument 'foo'"),
])
def test_a_bad_value_names_key_value_and_what_is_allowed(tmp_path, override, expected):
    assert expected in config_error(tmp_path, override)


def test_the_imagined_frames_per_iteration_are_bounded(tmp_path):
    message = config_error(tmp_path, "mpc.candidates=1024", "mpc.horizon=100")
    assert "mpc.candidates=1024 x mpc.horizon=100: 102400 imagined frames" in message and "at most 4096" in message


def test_the_turn_task_range_is_checked_by_its_env(tmp_path):
    assert "goal_distance" in config_error(tmp_path, "task=turn_goal", "task.goal_distance=[1,1e9]")


# --------------------------------------------------------------------------- the real recipe


@pytest.mark.parametrize("override,expected", [
    ("task.goal_distance=1e9", "goal_distance must be a finite number in (0, 30]"),
    ("episodes=1000000000000", "config episodes=1000000000000: expected an integer in [1, 10000]"),
])
def test_a_bad_task_or_episode_count_stops_at_once(tmp_path, override, expected):
    """goal_distance=1e9 made the reset search for ever; 10^12 episodes grew memory without end."""
    one_line_error(control("references=[random]", override, f"out={tmp_path / 'out'}"), expected)
    assert not (tmp_path / "out").exists()


def test_out_an_existing_run_folder_is_refused_and_left_alone(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    torch.manual_seed(0)
    save_run_model(run / "model.pt", build_world_model("acvg", 32, 2, **DEBUG), "acvg", 32, 2, dict(DEBUG))
    (run / "control.json").write_text('{"an earlier control run": "kept"}')
    before = snapshot(tmp_path)
    for extra in ([], ["overwrite=true"]):
        one_line_error(control(f"runs=[{run}]", f"out={run}", *extra),
                       f"config out='{run}': a training run folder (it holds model.pt)")
    assert snapshot(tmp_path) == before  # no .hydra/, no log file, nothing replaced


def test_overwrite_writes_beside_a_users_files_and_never_over_them(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    (out / "notes.md").write_text("mine")
    one_line_error(control("references=[random]", f"out={out}"), "holds 1 file(s) control did not write")
    before = snapshot(tmp_path)
    proc = control("references=[random]", "episodes=1", "task.max_steps=2", f"out={out}", "overwrite=true")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert snapshot(tmp_path)["results/notes.md"] == before["results/notes.md"]
    files = json.loads((out / MANIFEST).read_text())["files"]
    assert set(files) == {"control.json", "episodes.csv", "control.md", "control.rrd", "control_config.yaml",
                          "progress.jsonl"}
    assert sorted(p.name for p in out.iterdir()) == sorted([*files, MANIFEST, "notes.md"])


def test_a_progress_file_it_cannot_read_is_one_line_and_a_users_is_never_read(tmp_path):
    out = tmp_path / "results"
    args = ("references=[random]", "episodes=1", "task.max_steps=2", f"out={out}")
    assert control(*args).returncode == 0
    (out / "progress.jsonl").write_text("{not json\n")  # its own file, damaged
    before = snapshot(tmp_path)
    one_line_error(control(*args), "progress.jsonl: cannot be read to resume")
    assert snapshot(tmp_path) == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "progress.jsonl").write_text("a user's file")  # a name control writes, not written by control
    one_line_error(control(*args[:-1], f"out={mine}", "overwrite=true"), "'progress.jsonl'", "did not write it")
    assert (mine / "progress.jsonl").read_text() == "a user's file"

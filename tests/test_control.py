"""MPC in imagination on the real EgoCorridorGoal env: the image-space score, the evaluation seeds, the
loop end to end with both torchrl planners, outcomes taken from the env, and recipes/control.py."""

import csv
import importlib.util
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from acvg_rl.control import (MPCPolicy, RandomController, ScriptedReference, control_seeds, make_goal_env,
                             run_episode, summarise)
from acvg_rl.envs import EgoCorridorGoalEnv
from acvg_rl.data.recorder import reset_seed
from acvg_rl.evaluation.loading import save_run_model
from acvg_rl.world_model import ActionConvention, build_world_model, make_model_env

ROOT = Path(__file__).resolve().parents[1]
DEBUG_MODEL = {"widths": (8, 8, 16), "convlstm_channels": 16, "output_mode": "residual"}  # the debug preset's
#: the embedded world's normalizers and a training range like the recorded driver's
CONVENTION = ActionConvention((0.22, 2.84), (0.0, -0.56), (0.91, 0.56))


def _debug_model(name="acvg"):
    torch.manual_seed(0)
    model = build_world_model(name, 32, 2, **({} if name == "copy_last" else DEBUG_MODEL)).eval()
    model.action_convention = CONVENTION
    return model


def _mpc(model, planner="cem", **task):
    """An MPC policy and the real goal env in its model's convention (with the policy's history primer)."""
    policy = MPCPolicy(model, planner, context=3, horizon=2, candidates=4, top_k=2, optim_steps=1)
    env = make_model_env(make_goal_env(32, **task), model)
    env.append_transform(policy.primer())
    return env, policy


def test_evaluation_seeds_are_never_training_floor_plans():
    seeds = control_seeds(1000, 50)
    assert len(set(seeds)) == 50 and all(s % 2 == 1 for s in seeds)
    training = {reset_seed(d, "train", i) for d in range(4) for i in range(1000)}
    assert training.isdisjoint(seeds)


@pytest.mark.parametrize("planner", ["cem", "mppi"])
def test_mpc_loop_runs_end_to_end_on_the_real_env(planner):
    env, policy = _mpc(_debug_model(), planner, max_steps=4)
    applied = []
    results = [run_episode(env, policy, seed, on_step=lambda t, td, nxt: applied.append(td["action"].clone()))
               for seed in control_seeds(0, 2)]
    for r in results:
        assert 1 <= r.steps <= 4 and len(r.latencies) == r.steps
        assert [r.success, r.collided, r.truncated].count(True) == 1  # exactly one way to end
    actions = torch.stack(applied)
    low, high = torch.tensor(CONVENTION.low), torch.tensor(CONVENTION.high)
    assert ((actions >= low - 1e-6) & (actions <= high + 1e-6)).all()  # the model's training range
    s = summarise(results)
    assert s["episodes"] == 2 and 0 <= s["success_rate"] <= 1 and s["latency_ms_mean"] > 0


@pytest.mark.parametrize("planner", ["cem", "mppi"])
def test_plain_mpc_plans_without_the_actor_as_it_would_with_it(planner, monkeypatch):
    """Without a prior the planner gives every imagined action: the actor is not run, and the plan is the one
    the full model's imagination gives (the generator's state does not depend on the actor)."""
    import acvg_rl.control.mpc as mpc

    model = _debug_model()
    calls = []
    model.actor.register_forward_hook(lambda *args: calls.append(1))

    def decide(policy):
        env = make_model_env(make_goal_env(32, max_steps=4), model)
        env.append_transform(policy.primer())
        td = env.reset(seed=control_seeds(0, 1)[0])
        td = env.step(policy(td))  # a second decision plans from one real step of history
        torch.manual_seed(1)
        return policy(env.step_mdp(td))["action"]

    kwargs = dict(context=3, horizon=2, candidates=4, top_k=2, optim_steps=2)
    plain = mpc.MPCPolicy(model, planner, **kwargs)
    assert not plain.model.has_actor and plain.model.generator is model.generator
    action = decide(plain)
    assert calls == []
    monkeypatch.setattr(mpc, "planning_model", lambda world_model, prior, compile=False: world_model)
    with_actor = mpc.MPCPolicy(model, planner, **kwargs)
    assert with_actor.model.has_actor
    torch.testing.assert_close(decide(with_actor), action, rtol=0, atol=1e-6)
    assert calls  # the reference did run the actor
    assert mpc.MPCPolicy(model, planner, prior="actor", **kwargs).model is model  # a prior reads it


def test_compiled_mpc_chooses_the_eager_actions_and_leaves_the_model_as_it_was():
    model = _debug_model()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    step = model.generator._step
    kwargs = dict(context=3, horizon=2, candidates=4, top_k=2, optim_steps=1, warm_start="carry")
    chosen = {}
    for compile in (False, True):
        policy = MPCPolicy(model, "cem", compile=compile, **kwargs)
        env = make_model_env(make_goal_env(32, max_steps=3), model)
        env.append_transform(policy.primer())
        torch.manual_seed(0)
        chosen[compile] = env.rollout(3, policy, tensordict=env.reset(seed=control_seeds(0, 1)[0]))["action"]
    torch.testing.assert_close(chosen[True], chosen[False], rtol=0, atol=1e-5)
    assert model.generator._step == step  # the compiled step is the policy's copy's, not the given model's
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in before.items())


def test_a_compiled_step_that_cannot_compile_warns_once_and_steps_eagerly(monkeypatch):
    def no_compiler(fn, **kwargs):
        def fails(*args):
            raise RuntimeError("InvalidCxxCompiler: No working C++ compiler found\nmore")
        return fails

    monkeypatch.setattr(torch, "compile", no_compiler)
    calls = []
    from acvg_rl.control import mpc

    step = mpc.CompiledStep(lambda *args: calls.append(args) or sum(args))
    with pytest.warns(RuntimeWarning, match=r"torch.compile failed \(InvalidCxxCompiler: No working C\+\+ "
                                            r"compiler found\); the planner steps the generator eagerly"):
        assert step(1, 2) == 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once: the next steps are eager without a word
        assert step(3, 4) == 7
    assert calls == [(1, 2), (3, 4)]


def test_mpc_in_bf16_plans_in_a_bf16_imagination_and_acts_in_range():
    model = _debug_model()
    policy = MPCPolicy(model, "cem", context=3, horizon=2, candidates=4, top_k=2, optim_steps=1,
                       autocast_dtype=torch.bfloat16)
    env = make_model_env(make_goal_env(32, max_steps=3), model)
    env.append_transform(policy.primer())
    assert policy.imagination.autocast_dtype == torch.bfloat16
    policy.imagine = True
    seen = []
    result = run_episode(env, policy, control_seeds(0, 1)[0], on_step=lambda t, td, nxt: seen.append(td.clone()))
    assert 1 <= result.steps <= 3
    assert all(td["imagined_frame"].dtype == torch.float32 for td in seen)  # the env's specs hold under autocast
    assert all(policy.action_spec.is_in(td["action"]) for td in seen)


def test_outcomes_are_the_envs_own_terminations():
    """Replay the actions a model-based controller applied in a bare gymnasium env: the same success,
    collision and length. And a goal region covering the start makes every controller succeed on step 1,
    whatever its model imagines; a goal out of reach in the budget makes none succeed."""
    env, policy = _mpc(_debug_model(), max_steps=5)
    applied = []
    result = run_episode(env, policy, 3, on_step=lambda t, td, nxt: applied.append(
        (td["action"] * torch.tensor(CONVENTION.normalizers)).numpy()))
    bare = EgoCorridorGoalEnv(image_size=32, max_steps=5)
    bare.reset(seed=3)
    for step, action in enumerate(applied, 1):
        _, _, terminated, truncated, info = bare.step(action)
        if terminated or truncated:
            break
    assert (result.steps, result.success, result.collided, result.truncated) == \
        (step, bool(terminated and info["success"]), bool(info["collided"]), truncated)

    for model in (_debug_model(), _debug_model("copy_last")):
        easy, policy = _mpc(model, goal_radius=5.0, max_steps=5)
        r = run_episode(easy, policy, 7)
        assert (r.success, r.steps) == (True, 1)
    far, policy = _mpc(_debug_model(), goal_distance=3.0, max_steps=3)
    r = run_episode(far, policy, 7)
    assert not r.success and r.steps <= 3


def test_references_are_seeded():
    env = make_goal_env(32, max_steps=5)
    space = env._env.action_space
    a = [run_episode(env, RandomController(space.low, space.high), 9).episode_return for _ in range(2)]
    assert a[0] == a[1]
    scripted = ScriptedReference(env._env)
    b = [run_episode(env, scripted, 9).episode_return for _ in range(2)]
    assert b[0] == b[1]


def test_control_recipe_writes_the_table(tmp_path):
    (tmp_path / "acvg").mkdir()
    save_run_model(tmp_path / "acvg" / "model.pt", _debug_model(), "acvg", 32, 2, dict(DEBUG_MODEL))
    out = tmp_path / "control"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "control.py"), f"runs=[{tmp_path / 'acvg'}]", "planners=[cem,mppi]",
         "episodes=2", "task.max_steps=3", "mpc.context=3", "mpc.horizon=2", "mpc.candidates=4", "mpc.top_k=2",
         "mpc.optim_steps=1", f"out={out}", "progress=false"],
        cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "control.json").read_text())
    small = "context=3, horizon=2, candidates=4, top_k=2, optim_steps=1"  # the settings departing from control.yaml's
    assert list(report["controllers"]) == [f"MPC acvg (cem, {small})", f"MPC acvg (mppi, {small})",
                                           f"MPC copy_last (cem, {small})", f"MPC copy_last (mppi, {small})",
                                           "random", "scripted"]
    assert report["seeds"] == control_seeds(1000, 2)
    assert (out / "control.rrd").stat().st_size > 0 and f"| MPC acvg (cem, {small}) |" in (out / "control.md").read_text()
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 6 * 2


def _control_recipe():
    spec = importlib.util.spec_from_file_location("control_recipe", ROOT / "recipes" / "control.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_mpc_labels_name_the_planner_settings_that_depart_from_the_defaults():
    label = _control_recipe()._mpc_label
    defaults = {"context": 5, "horizon": 3, "candidates": 8, "top_k": 3, "optim_steps": 2, "temperature": 10.0,
                "warm_start": "window"}
    assert label("acvg", "cem", "none", defaults) == "MPC acvg (cem)"
    assert label("acvg", "cem", "actor", defaults) == "MPC acvg (cem, actor prior)"
    half = {**defaults, "optim_steps": 1}
    assert label("acvg", "cem", "actor", half) == "MPC acvg (cem, actor prior, optim_steps=1)"
    hot = {**defaults, "temperature": 1.0, "warm_start": "carry"}
    assert label("acvg", "cem", "none", hot) == "MPC acvg (cem, warm_start=carry)"  # CEM has no temperature
    assert label("acvg", "mppi", "none", hot) == "MPC acvg (mppi, temperature=1.0, warm_start=carry)"


def _outcomes(out: Path) -> list[tuple]:
    """episodes.csv without the measured latency."""
    rows = csv.DictReader(open(out / "episodes.csv"))
    return [(r["controller"], r["seed"], r["success"], r["collided"], r["steps"], r["episode_return"]) for r in rows]


def test_control_recipe_resumes_a_stopped_run_to_the_uninterrupted_runs_episodes(tmp_path, monkeypatch):
    (tmp_path / "acvg").mkdir()
    save_run_model(tmp_path / "acvg" / "model.pt", _debug_model(), "acvg", 32, 2, dict(DEBUG_MODEL))
    recipe = _control_recipe()
    base = [f"runs=[{tmp_path / 'acvg'}]", "references=[copy_last,random]", "task.max_steps=3", "mpc.context=3",
            "mpc.horizon=2", "mpc.candidates=4", "mpc.top_k=2", "mpc.optim_steps=1", "progress=false"]

    def config(*overrides):
        with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
            return compose(config_name="control", overrides=[*base, *overrides])

    recipe.control(config("episodes=3", f"out={tmp_path / 'whole'}"))
    real, ran = recipe.run_episode, []

    class Stopped(Exception):
        pass

    def counted(*args, stop_after=None, **kwargs):
        if stop_after is not None and len(ran) == stop_after:
            raise Stopped
        ran.append(args[2])
        return real(*args, **kwargs)

    stopped = tmp_path / "stopped"
    monkeypatch.setattr(recipe, "run_episode", lambda *a, **k: counted(*a, stop_after=4, **k))
    with pytest.raises(Stopped):  # stopped after 4 of the 9 episodes (3 controllers x 3)
        recipe.control(config("episodes=3", f"out={stopped}"))
    assert (stopped / "progress.jsonl").is_file() and not (stopped / "control.json").exists()
    monkeypatch.setattr(recipe, "run_episode", counted)
    ran.clear()
    recipe.control(config("episodes=3", f"out={stopped}"))
    # the 5 left, and the recorded episode again (its recording was lost with the stopped run)
    assert len(ran) == 5 + 1 and (stopped / "control.rrd").stat().st_size > 0
    assert _outcomes(stopped) == _outcomes(tmp_path / "whole")
    ran.clear()
    recipe.control(config("episodes=4", f"out={stopped}"))  # one more episode per controller, the rest kept
    assert ran == [control_seeds(1000, 4)[-1]] * 3
    assert _outcomes(stopped)[:3] == _outcomes(tmp_path / "whole")[:3]
    ran.clear()
    recipe.control(config("episodes=4", "task.max_steps=2", f"out={stopped}"))  # another task: starts over
    assert len(ran) == 12


@pytest.mark.parametrize("override, message", [
    ("mpc.context=1", "mpc.context=1: expected an integer >= 2"),
    ("planners=[ilqr]", "planners=['ilqr']: expected a list of cem, mppi"),
    ("references=[oracle]", "references=['oracle']"),
    ("mpc.top_k=9", "mpc.top_k=9: expected at most mpc.candidates=8"),
    ("precision=fp16", "precision=fp16: expected fp32, auto or bf16"),
    ("channels_last=2", "channels_last=2: expected true or false"),
    ("mpc.compile=2", "mpc.compile=2: expected true or false"),
    ("runs=[/nonexistent/run]", "/nonexistent/run: no model.pt"),
])
def test_control_recipe_bad_config_is_one_line(override, message, tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "control.py"), override, f"out={tmp_path}"],
                          cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1
    assert message in proc.stderr and proc.stderr.strip().startswith("error:") and "Traceback" not in proc.stderr


def test_paired_difference_by_episode_seed(tmp_path):
    from acvg_rl.control.paired import paired_difference, read_episodes

    path = tmp_path / "episodes.csv"
    lines = ["controller,seed,success,collided,truncated,steps,episode_return,latency_ms_mean"]
    for seed, (sa, sb) in zip((1, 3, 5, 7), ((True, False), (True, True), (False, False), (True, False))):
        lines.append(f"A,{seed},{sa},False,{not sa},10,0.0,1.0")
        lines.append(f"B,{seed},{sb},{not sb},False,10,0.0,1.0")
    lines.append("B,9,True,False,False,10,0.0,1.0")  # a seed only B ran: not paired
    path.write_text("\n".join(lines) + "\n")
    rows = read_episodes(path)
    d = paired_difference(rows["A"], rows["B"])
    assert d["episodes"] == 4 and (d["only_a_succeeded"], d["only_b_succeeded"]) == (2, 0)
    # differences 1, 0, 0, 1: mean 0.5, sd 0.577, t(3) 3.182 -> half-width 0.918
    assert d["success"]["difference"] == pytest.approx(0.5)
    assert d["success"]["ci95"] == pytest.approx([0.5 - 0.9187, 0.5 + 0.9187], abs=1e-3)
    assert d["collided"]["difference"] == pytest.approx(-0.75)


def test_paired_pools_a_label_over_files_and_refuses_one_seed_twice(tmp_path, capsys):
    from acvg_rl.control.paired import main as paired_main

    header = "controller,seed,success,collided,truncated,steps,episode_return,latency_ms_mean"
    for name, seed in (("a.csv", 1), ("b.csv", 3), ("c.csv", 1)):
        (tmp_path / name).write_text(f"{header}\nA,{seed},True,False,False,10,0.0,1.0\nB,{seed},False,False,True,"
                                     f"10,0.0,1.0\n")
    paired_main([str(tmp_path / "a.csv"), str(tmp_path / "b.csv"), "--pair", "A", "B"])
    assert "| A | B | 2 | +1.00" in capsys.readouterr().out  # seeds 1 and 3 pooled
    with pytest.raises(SystemExit, match="ran seed 1"):
        paired_main([str(tmp_path / "a.csv"), str(tmp_path / "c.csv"), "--pair", "A", "B"])


def test_paired_labels_a_one_agent_file_by_its_folder(tmp_path, capsys):
    from acvg_rl.control.paired import main as paired_main

    (tmp_path / "ppo").mkdir()
    (tmp_path / "ppo" / "episodes.csv").write_text(  # as recipes/train_model_free.py writes it: no controller column
        "seed,success,collided,truncated,steps,episode_return,latency_ms_mean\n1,True,False,False,10,0.0,1.0\n"
        "3,False,True,False,10,0.0,1.0\n")
    (tmp_path / "control.csv").write_text("controller,seed,success,collided,truncated,steps,episode_return,"
                                          "latency_ms_mean\nA,1,False,False,True,10,0.0,1.0\nA,3,False,False,True,"
                                          "10,0.0,1.0\n")
    paired_main([str(tmp_path / "ppo" / "episodes.csv"), str(tmp_path / "control.csv"), "--pair", "ppo", "A"])
    assert "| ppo | A | 2 | +0.50" in capsys.readouterr().out

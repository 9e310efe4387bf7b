"""Control on the real environment: model-predictive control with trained world models, measured.

    python recipes/control.py runs=[runs/acvg,runs/acvg_fa]
    python recipes/control.py runs=[runs/acvg] planners=[cem,mppi] episodes=50 out=runs/control_acvg
    python recipes/control.py references=[copy_last,random,scripted]        # no trained model needed
    python recipes/control.py task=turn_goal references=[copy_last,random,scripted,straight,route_oracle]

Every controller drives the same seeded episodes of the task (a TorchRL GymEnv; `task=goal`, the default:
acvg_rl/EgoCorridorGoal-v0; `task=turn_goal`: acvg_rl/EgoCorridorTurnGoal-v0, configs/task/) on
floor plans never used in training: MPC with each run's model and each planner (torchrl's CEMPlanner /
MPPIPlanner inside an ImaginationEnv, re-planning every real step from the last K real frames, scored on
the imagined frames), MPC with the copy-last model (it knows nothing), random actions and the scripted
driver; on request full speed straight ahead and the privileged route oracle (turn_goal). Success,
collisions and timeouts are the env's own terminations. Writes OUT/control.json, episodes.csv,
control.md and control.rrd (one episode, real and imagined frames side by side); every finished episode is
kept in OUT/progress.jsonl, so the same command again resumes a stopped run, and a larger `episodes` adds to a
finished one. Every option is a hydra override; see configs/control.yaml.
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from acvg_rl.control import (ForwardSpeedReward, GoalViewReward, MPCPolicy, RandomController, RouteOracle,
                             ScriptedReference, StraightAhead, control_seeds, make_goal_env, run_episode, summarise)
from acvg_rl.control.episodes import SUMMARY_HEADER, summary_row
from acvg_rl.control.config_check import OUTPUTS, TOOL, claim_output_folder, validate_control_config
from acvg_rl.control.progress import PROGRESS_FILE, EpisodeProgress, progress_key
from acvg_rl.data.errors import DataError
from acvg_rl.data.transforms import float_to_frames
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.world_model import ActionConvention, build_world_model, make_model_env
from acvg_rl.world_model.model_file import model_file_path
from acvg_rl.training.setup import resolve_autocast, resolve_device


@hydra.main(config_path="../configs", config_name="control", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    try:
        return control(cfg)
    except (DataError, FileNotFoundError, ValueError) as e:  # a user's path or value: one line, no traceback
        raise SystemExit(f"error: {e}") from None


def control(cfg: DictConfig) -> dict:
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    validate_control_config(cfg)  # every key's type and range, and whether `out` may be written, before anything
    if cfg.num_threads:
        torch.set_num_threads(int(cfg.num_threads))
    device = resolve_device(cfg.device)
    autocast_dtype = resolve_autocast(cfg.precision, device)  # the imagined steps only; the real env is the env

    models: dict[str, Any] = {}
    for run in cfg.runs:
        model, record = load_run_model(run, device, channels_last=bool(cfg.channels_last))
        label = record["model_name"] if record["model_name"] not in models else Path(run).resolve().name
        if label in models:
            raise SystemExit(f"error: two runs would both be called {label!r}; give them distinct folder names")
        models[label] = model
    sizes = {m.image_size for m in models.values()}
    if len(sizes) > 1:
        raise DataError(f"the runs were trained on different frame sizes {sorted(sizes)}; control needs one")
    image_size = int(cfg.image_size or (sizes.pop() if sizes else 64))
    if models and image_size != next(iter(models.values())).image_size:
        raise DataError(f"image_size={image_size}, but the runs were trained on {sizes}px frames")
    if "copy_last" in cfg.references:
        models["copy_last"] = build_world_model("copy_last", image_size, 2).to(device)

    task = OmegaConf.to_container(cfg.task)
    task_id = task.pop("id")
    env = make_goal_env(image_size, task_id, **task)
    gym_env = env._env  # the gymnasium env under the GymEnv: the scripted driver reads its camera rays
    low, high = gym_env.action_space.low, gym_env.action_space.high
    normalizers = list(cfg.action_normalizers) if cfg.action_normalizers else np.maximum(np.abs(low), np.abs(high))

    # What each model's actions mean: model.pt records it; older runs and copy-last get the env's range
    # (normalizers: action_normalizers or the Box's high), copy-last the first run's when there is one.
    fallback = ActionConvention(tuple(float(n) for n in normalizers), tuple(float(v) for v in low / normalizers),
                                tuple(float(v) for v in high / normalizers))
    for model in models.values():
        if model.action_convention is None:
            model.action_convention = next((m.action_convention for m in models.values()
                                            if m.action_convention is not None), fallback)

    controllers: dict[str, Any] = {}
    envs: dict[str, Any] = {}  # the env each controller acts in: the real one, or it in the model's convention
    mpc_cfg = OmegaConf.to_container(cfg.mpc)
    speed_weight, priors = mpc_cfg.pop("speed_weight"), mpc_cfg.pop("priors", ["none"])
    bounds = mpc_cfg.pop("action_bounds", None)
    for name, model in models.items():
        for planner in cfg.planners:
            for prior in priors:
                label = _mpc_label(name, planner, prior, mpc_cfg)
                high_v = bounds[1][0] if bounds else model.action_convention.high[0]
                rewards = [GoalViewReward(**OmegaConf.to_container(cfg.score)),
                           ForwardSpeedReward(speed_weight, scale=max(float(high_v), 1e-6))]
                policy = MPCPolicy(model, planner, rewards=rewards, prior=prior, action_bounds=bounds,
                                   device=device, autocast_dtype=autocast_dtype, **mpc_cfg)
                model_env = make_model_env(make_goal_env(image_size, task_id, **task), model)
                model_env.append_transform(policy.primer())
                controllers[label], envs[label] = policy, model_env
    if "random" in cfg.references:
        controllers["random"] = RandomController(low, high)
    if "scripted" in cfg.references:
        controllers["scripted"] = ScriptedReference(gym_env)
    if "straight" in cfg.references:
        controllers["straight"] = StraightAhead(high)
    if "route_oracle" in cfg.references:
        controllers["route_oracle"] = RouteOracle(gym_env)

    seeds = control_seeds(cfg.seed, cfg.episodes)
    # Every finished episode is committed to OUT/progress.jsonl: the same command again resumes from it.
    key = progress_key(OmegaConf.to_container(cfg, resolve=True), [model_file_path(r) for r in cfg.runs])
    progress = EpisodeProgress(cfg.out, TOOL, key, overwrite=bool(cfg.overwrite), outputs=OUTPUTS)
    folder = claim_output_folder(cfg)  # staged, then moved in: never over a file control did not write
    out = folder.staging
    if progress.resumed:
        print(f"resuming: {progress.resumed} finished episodes in {Path(cfg.out) / PROGRESS_FILE}")
    record_label = _record_label(cfg, controllers)
    recorded = (Path(cfg.out) / "control.rrd").is_file()
    summaries, rows = {}, []
    for label, controller in controllers.items():
        results = []
        for i, seed in enumerate(tqdm(seeds, desc=label, disable=not cfg.progress, leave=False)):
            record = label == record_label and i == cfg.record.episode
            done = progress.get(label, seed)
            if done is not None and not (record and not recorded):  # (a lost recording is run again: seeded)
                results.append(done)
                continue
            recorder = _EpisodeRecorder(out / "control.rrd", label, controller) if record else None
            if isinstance(controller, MPCPolicy):
                torch.manual_seed(seed)  # torchrl's planners draw candidates from the global generator
            results.append(run_episode(envs.get(label, env), controller, seed, on_step=recorder))
            if recorder is not None:
                recorder.close()
            progress.add(label, results[-1])
        summaries[label] = summarise(results)
        rows += [{"controller": label, **r.row()} for r in results]
        s = summaries[label]
        print(f"{label:28s} success {s['success_rate']:.2f}  collisions {s['collision_rate']:.2f}  "
              f"steps {s['steps_mean']:.1f}  latency {s['latency_ms_mean']:.1f} ms/step")
    env.close()

    report = {"runs": [str(r) for r in cfg.runs], "seeds": seeds, "config": OmegaConf.to_container(cfg),
              "controllers": summaries}
    (out / "control.json").write_text(json.dumps(report, indent=1))
    with open(out / "episodes.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / "control.md").write_text("\n".join(format_table(report)) + "\n")
    out, _ = folder.commit()
    print("\n".join(["", *format_table(report), "",
                     f"numbers {out / 'control.json'}, {out / 'episodes.csv'}"
                     + (f" | recording: rerun {out / 'control.rrd'}" if record_label else "")]))
    return report


def format_table(report: dict) -> list[str]:
    """The markdown table of control.md."""
    cfg = report["config"]
    lines = [f"{len(report['seeds'])} episodes of {cfg['task']['id']} per controller (reset seeds "
             f"{report['seeds'][0]}..{report['seeds'][-1]}, odd: floor plans never used in training); "
             f"budget {cfg['task']['max_steps']} steps; MPC: K={cfg['mpc']['context']}, horizon "
             f"{cfg['mpc']['horizon']}, {cfg['mpc']['candidates']} candidates, top {cfg['mpc']['top_k']}, "
             f"{cfg['mpc']['optim_steps']} iterations. Rates with 95% Wilson intervals.", "", *SUMMARY_HEADER]
    return lines + [summary_row(label, s) for label, s in report["controllers"].items()]


# The planner settings a row's label names when they depart from configs/control.yaml's: two rows of one
# model and planner at different compute get different labels, so their episodes can be paired.
_LABELLED_MPC_KEYS = ("context", "horizon", "candidates", "top_k", "optim_steps", "temperature", "warm_start")
_DEFAULT_MPC = OmegaConf.load(Path(__file__).resolve().parents[1] / "configs" / "control.yaml").mpc


def _mpc_label(name: str, planner: str, prior: str, mpc_cfg: dict) -> str:
    """`MPC acvg (cem, actor prior, optim_steps=1)`: the model, the planner, the prior, and what departs."""
    defaults = _DEFAULT_MPC
    parts = [planner] + (["actor prior"] if prior == "actor" else [])
    parts += [f"{k}={mpc_cfg[k]}" for k in _LABELLED_MPC_KEYS
              if k in mpc_cfg and k in defaults and mpc_cfg[k] != defaults[k]
              and not (k == "temperature" and planner != "mppi")]
    return f"MPC {name} ({', '.join(parts)})"


def _record_label(cfg: DictConfig, controllers: dict) -> str | None:
    if not cfg.record.enabled:
        return None
    if not 0 <= cfg.record.episode < cfg.episodes:
        raise ValueError(f"config record.episode={cfg.record.episode}: expected 0..{cfg.episodes - 1}")
    if cfg.record.controller is not None:
        if cfg.record.controller not in controllers:
            raise ValueError(f"config record.controller={cfg.record.controller}: expected one of {list(controllers)}")
        return cfg.record.controller
    mpc = [k for k, c in controllers.items() if isinstance(c, MPCPolicy)]
    return mpc[0] if mpc else next(iter(controllers))


class _EpisodeRecorder:
    """A rerun recording of one episode: real frame, the goal view, the model's imagined next frame (under
    the action taken) beside the real next frame, the actions and the env's reward."""

    def __init__(self, path: Path, label: str, controller: Any) -> None:
        import rerun as rr

        self.rr, self.controller = rr, controller
        self.rec = rr.RecordingStream("acvg_rl_control")
        self.rec.save(str(path))
        self.rec.log("label", rr.TextDocument(label), static=True)
        if isinstance(controller, MPCPolicy):
            controller.imagine = True

    def __call__(self, t: int, td, nxt) -> None:
        rr = self.rr
        self.rec.set_time("step", sequence=t)
        if t == 0:
            self.rec.log("goal", rr.Image(_picture(td.get("goal"))), static=True)
        self.rec.log("real/now", rr.Image(_picture(td.get("frame"))))
        real = _picture(nxt.get("frame"))
        self.rec.log("real/next", rr.Image(real))
        imagined = td.get("imagined_frame", None)
        if imagined is not None:
            img = _picture(imagined)
            self.rec.log("imagined/next", rr.Image(img))
            self.rec.log("side_by_side", rr.Image(np.concatenate([real, img], axis=1)))  # real | imagined
        for d, name in enumerate(("v", "w")):
            self.rec.log(f"action/{name}", rr.Scalars(float(td.get("action")[d])))
        self.rec.log("reward", rr.Scalars(float(nxt.get("reward"))))

    def close(self) -> None:
        if isinstance(self.controller, MPCPolicy):
            self.controller.imagine = False
        self.rec.flush()
        self.rec.disconnect()



def _picture(frame: torch.Tensor) -> np.ndarray:
    """uint8 [H, W, 3] for rerun: the real env's frames as they are, the model's (float [3, H, W]) converted."""
    if frame.is_floating_point():
        return float_to_frames(frame.cpu()).permute(1, 2, 0).numpy()
    return frame.cpu().numpy()


if __name__ == "__main__":
    main()

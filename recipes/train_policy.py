"""Train a goal-conditioned policy inside a trained world model's imagination, then run it on the real env.

    python recipes/train_policy.py run=runs/acvg out=runs/policy
    python recipes/train_policy.py run=runs/acvg out=runs/policy_turn task=turn_goal steps=5000
    python recipes/train_policy.py run=runs/acvg out=/tmp/policy policy=tiny      # a quick check that it runs

Every update draws `batch` real context windows (K frames) from the data the world model trained on, each
with a hindsight goal (a real frame lo..hi steps later), imagines `horizon` steps with the policy inside an
ImaginationEnv (differentiable), and applies torchrl's DreamerActorLoss (the policy climbs the lambda-return
through the imagined frames) and DreamerValueLoss (the value regresses it). Rewards: GoalViewReward (pictures
only) + ForwardSpeedReward. bc_weight > 0 adds behaviour cloning of the action the log took at each context's last
frame (BehaviourCloningLoss); imagination=false trains by cloning alone, the no-model reference. The policy then drives `eval.episodes` seeded episodes of the real goal task
through make_model_env (odd reset seeds: floor plans never in any training data). The only real-env data
behind the policy is the world model's training split; its size is in the report.

Writes OUT/policy.pt, eval.json, episodes.csv, results.md, policy_config.yaml and OUT/training/ (config.yaml,
checkpoints/, logs/). Re-running the same command resumes from the newest checkpoint; a finished run only
re-evaluates. Every option is a hydra override; see configs/policy.yaml.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torch.nn.utils import clip_grad_norm_
from torchrl.objectives import DreamerActorLoss, DreamerValueLoss
from torchrl.record.loggers import get_logger
from tqdm import tqdm

import acvg_rl
from acvg_rl.agents import BehaviourCloningLoss, make_policy, make_value
from acvg_rl.agents.networks import OBSERVATION_KEYS
from acvg_rl.config_rules import (check_known_keys, check_same_training, BOOL, FINITE, TEXT, ConfigError, Rule,
                                  check_all, check_device, fail, integer, is_int, lookup, number, one_of, optional,
                                  resolve, subset_of)
from acvg_rl.control import (ForwardSpeedReward, GoalViewReward, control_seeds, make_goal_env,
                             run_episode, summarise)
from acvg_rl.data.dataset import make_replay_buffer, read_metadata
from acvg_rl.control.config_check import check_goal_task
from acvg_rl.control.episodes import SUMMARY_HEADER, summary_row
from acvg_rl.reporting.output_folder import OutputFolder, check_output_folder
from acvg_rl.training.checkpoint import load_latest_checkpoint, save_checkpoint
from acvg_rl.training.setup import resolve_device
from acvg_rl.training.trainer import TrainingDiverged
from acvg_rl.world_model import ContextSampler, ImaginationEnv, make_model_env
from acvg_rl.yaml_file import read_yaml_file

CONFIG_FILE = "configs/policy.yaml"
TOOL = "train_policy"
#: what the recipe writes into `out` (never over a file of these names it did not write)
OUTPUTS = ("policy.pt", "eval.json", "episodes.csv", "results.md", "policy_config.yaml", "training")
#: the keys a checkpoint was trained with: a resume must keep them (steps and eval.* may change)
TRAINING_KEYS = ("run", "seed", "batch", "horizon", "gamma", "lmbda", "actor_lr", "value_lr", "grad_clip", "context",
                 "goal_offset", "reward", "bc_weight", "imagination", "observations")
#: what a checkpoint written before a key existed was trained with
EARLIER_DEFAULTS = {"bc_weight": 0.0, "imagination": True, "observations": list(OBSERVATION_KEYS)}
DEFAULT_CONTEXT = 5
MAX_CONTEXT = 64
MAX_GOAL_OFFSET = 1000
#: batch x horizon: the imagined frames of one update, all held in the autograd graph
MAX_IMAGINED_FRAMES = 4096


@hydra.main(config_path="../configs", config_name="policy", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    try:
        return train_policy(cfg)
    except (ValueError, FileNotFoundError, TrainingDiverged) as e:  # a user's path or value: one line, no traceback
        raise SystemExit(f"error: {e}") from None


def train_policy(cfg: DictConfig) -> dict:
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    check_config(cfg)  # every key's type and range, the task, and whether `out` may be written, before anything
    if cfg.num_threads:
        torch.set_num_threads(int(cfg.num_threads))
    device = resolve_device(cfg.device)
    out = Path(cfg.out)

    # 1. The world model, the data it trained on, and imagination starting from that data's real windows.
    torch.manual_seed(cfg.seed)
    model = acvg_rl.load_world_model(cfg.run, device)
    dataset = acvg_rl.run_dataset(cfg.run)
    metadata = read_metadata(dataset)
    real_frames = metadata["splits"]["train"]["frames"]  # the only real-env data behind the policy
    context = cfg.context if cfg.context is not None else run_context(cfg.run)
    lo, hi = cfg.goal_offset
    buffer = make_replay_buffer(dataset, "train", batch_size=cfg.batch, slice_len=context + hi, model_inputs=False)
    contexts = ContextSampler(buffer, context=context, goal_offset=(lo, hi))
    rewards = [GoalViewReward(clearance_weight=cfg.reward.clearance_weight, goal_weight=cfg.reward.goal_weight),
               ForwardSpeedReward(weight=cfg.reward.speed_weight)]
    env = ImaginationEnv(model, context_source=contexts, reward=rewards, differentiable=True)

    # 2. The policy and value (read `observations`: "frame", "flow", "goal" by default), torchrl's Dreamer losses,
    # behaviour cloning, and their optimizers.
    keys = tuple(cfg.observations)
    policy = make_policy(model.image_size, env.action_spec, keys=keys).to(device)
    value = make_value(model.image_size, keys=keys).to(device)
    actor_loss = DreamerActorLoss(policy, value, env, imagination_horizon=cfg.horizon)
    actor_loss.set_keys(belief="goal")  # the goal travels with the start states into imagination
    actor_loss.make_value_estimator(gamma=cfg.gamma, lmbda=cfg.lmbda)
    value_loss = DreamerValueLoss(value, gamma=cfg.gamma)
    bc_loss = BehaviourCloningLoss(policy)  # the logged action at each context's last real frame, its hindsight goal
    opt_actor = torch.optim.Adam(policy.parameters(), lr=cfg.actor_lr)
    opt_value = torch.optim.Adam(value.parameters(), lr=cfg.value_lr)

    # 3. Resume from the newest checkpoint, or claim `out` and start.
    resolved = resolve(cfg)
    trained_with = {k: resolved[k] for k in TRAINING_KEYS} | {"run": str(Path(cfg.run).resolve()), "context": context}
    ckpt_dir = out / "training" / "checkpoints"
    found = load_latest_checkpoint(ckpt_dir)
    start = 0
    if found is not None:
        state, path = found
        check_same_training(EARLIER_DEFAULTS | state["trained_with"], trained_with, TRAINING_KEYS, path)
        policy.load_state_dict(state["policy"])
        value.load_state_dict(state["value"])
        opt_actor.load_state_dict(state["opt_actor"])
        opt_value.load_state_dict(state["opt_value"])
        torch.set_rng_state(state["rng"])
        start = int(state["step"])
        print(f"resumed from {path} (step {start} of {cfg.steps})")
        if start > cfg.steps:
            raise ConfigError(f"config steps={cfg.steps}: {path} is already at step {start}; expected steps >= {start}")
    else:
        folder = OutputFolder.claim(out, TOOL, outputs=OUTPUTS)
        (folder.staging / "training").mkdir()
        (folder.staging / "training" / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        folder.commit()  # `out` now records training/ as this tool's: a re-run may resume into it

    def checkpoint(step: int) -> None:
        save_checkpoint(ckpt_dir, {"step": step, "policy": policy.state_dict(), "value": value.state_dict(),
                                   "opt_actor": opt_actor.state_dict(), "opt_value": opt_value.state_dict(),
                                   "rng": torch.get_rng_state(), "trained_with": trained_with},
                        keep=cfg.keep_checkpoints)

    # 4. Train in imagination.
    logger = get_logger(cfg.logger.backend, logger_name=str(out / "training"), experiment_name="logs")
    bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, desc="policy", disable=not cfg.progress)
    for step in bar:
        starts = contexts(cfg.batch).rename_key_("context", "state").to(device)  # real windows + hindsight goals
        loss, scalars = torch.zeros((), device=device), {}
        if cfg.imagination:
            actor_out, imagined = actor_loss(starts)
            loss = loss + actor_out["loss_actor"]
            scalars |= {"loss_actor": actor_out["loss_actor"].item(),
                        "imagined_reward": imagined.get(("next", "reward")).mean().item()}
        if cfg.bc_weight > 0:
            bc_out = bc_loss(logged_steps(starts))
            loss = loss + cfg.bc_weight * bc_out["loss_bc"]
            scalars["loss_bc"] = bc_out["loss_bc"].item()
        opt_actor.zero_grad()
        loss.backward()
        scalars["grad_norm_actor"] = clip_grad_norm_(policy.parameters(), cfg.grad_clip or math.inf).item()
        opt_actor.step()
        if cfg.imagination:
            value_out, _ = value_loss(imagined)
            opt_value.zero_grad()
            value_out["loss_value"].backward()
            value_norm = clip_grad_norm_(value.parameters(), cfg.grad_clip or math.inf)
            opt_value.step()
            scalars |= {"loss_value": value_out["loss_value"].item(), "grad_norm_value": value_norm.item()}
        if not all(map(math.isfinite, scalars.values())):
            raise TrainingDiverged(f"training diverged at step {step + 1}: {scalars}; lower actor_lr/value_lr or set "
                               f"grad_clip (the newest checkpoint is in {ckpt_dir})")
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            for name, v in scalars.items():
                logger.log_scalar(name, v, step=step + 1)
            bar.set_postfix({k.removeprefix("loss_").replace("imagined_", ""): f"{v:.3g}" for k, v in scalars.items()
                             if not k.startswith("grad_norm")})
        if (step + 1) % cfg.checkpoint_every == 0 or step + 1 == cfg.steps:
            checkpoint(step + 1)
    bar.close()

    # 5. The policy on the real env: its frames, flow and goal in the model's convention, its actions mapped
    # to the env's units by make_model_env; the same seeded episodes and summary as recipes/control.py.
    policy = policy.cpu().eval()
    task = OmegaConf.to_container(cfg.task, resolve=True)
    real_env = make_model_env(make_goal_env(model.image_size, task.pop("id"), **task), model)
    seeds = control_seeds(cfg.eval.seed, cfg.eval.episodes)
    results = [run_episode(real_env, policy, seed) for seed in
               tqdm(seeds, desc="real episodes", disable=not cfg.progress, leave=False)]
    real_env.close()
    summary = summarise(results)

    # 6. Results: written into a staging folder, then moved into `out` (only over files this tool wrote).
    low, high = env.action_spec.space.low, env.action_spec.space.high
    report = {"run": str(cfg.run), "dataset": str(dataset), "world_model_real_frames": real_frames,
              "steps": cfg.steps, "imagined_steps": cfg.steps * cfg.batch * cfg.horizon * bool(cfg.imagination),
              "context": context,
              "task": cfg.task.id, "seeds": seeds, "summary": summary, "config": resolved}
    folder = OutputFolder.claim(out, TOOL, outputs=OUTPUTS)
    convention = model.action_convention  # what the real env needs to speak the policy's actions (load_policy)
    normalizers = {} if convention is None else {"action_normalizers": list(convention.normalizers)}
    torch.save({"kind": "imagination", "policy": policy.state_dict(), "value": value.cpu().state_dict(),
                "image_size": model.image_size, **normalizers, "action_low": low.cpu().tolist(),
                "action_high": high.cpu().tolist(), "keys": list(policy.in_keys),
                "step": cfg.steps, "run": str(cfg.run)}, folder.staging / "policy.pt")
    (folder.staging / "eval.json").write_text(json.dumps(report, indent=1))
    with open(folder.staging / "episodes.csv", "w", newline="") as f:
        rows = [r.row() for r in results]
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (folder.staging / "results.md").write_text("\n".join(format_results(report)) + "\n")
    (folder.staging / "policy_config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    folder.commit()
    print("\n".join(["", *format_results(report), "", f"numbers {out / 'eval.json'}, {out / 'episodes.csv'}"]))
    return report


def logged_steps(starts: TensorDict) -> TensorDict:
    """What behaviour cloning reads from the real windows: the last context frame x_(K-1), its flow, the hindsight
    goal, and the action the log took there, a_(K-1) (the policy's observation on the real env and its action)."""
    last = starts.get("state")[:, -1]
    return TensorDict({"frame": last.get("frame"), "flow": last.get("flow"), "goal": starts.get("goal"),
                       "logged_action": last.get("action")}, batch_size=starts.batch_size)


def run_context(run: str | Path) -> int:
    """K of the run's own training (`context` in its config.yaml) when it is a plain integer, else 5."""
    run = Path(run)
    config = read_yaml_file((run if run.is_dir() else run.parent) / "config.yaml")
    k = config.get("context") if isinstance(config, dict) else None
    return k if is_int(k) and 1 <= k <= MAX_CONTEXT else DEFAULT_CONTEXT


def format_results(report: dict) -> list[str]:
    """results.md: what the policy was trained on and how it did on the real env."""
    cfg, s = report["config"], report["summary"]
    goals = f"hindsight goals {cfg['goal_offset'][0]}..{cfg['goal_offset'][1]} steps ahead"
    bc = (f"behaviour cloning of the logged actions (weight {cfg['bc_weight']}, the context's last frame, {goals})"
          if cfg.get("bc_weight", 0) > 0 else "")
    if cfg.get("imagination", True):
        how = (f"{report['steps']} updates of {cfg['batch']} imagined trajectories x {cfg['horizon']} steps "
               f"({report['imagined_steps']} imagined steps) from K={report['context']} real frames, {goals}; "
               f"torchrl's DreamerActorLoss and DreamerValueLoss (gamma {cfg['gamma']}, lambda {cfg['lmbda']})"
               + (f", plus {bc}" if bc else "") + ".")
        title, row = "# A policy trained in imagination", "policy (imagination)"
    else:
        how = f"{report['steps']} updates of {cfg['batch']} real contexts: {bc} alone, no imagination."
        title, row = "# A policy cloned from the world model's data (no imagination)", "policy (behaviour cloning)"
    return [
        title, "",
        f"World model {report['run']}, trained on {report['world_model_real_frames']} real env frames (the train "
        f"split of {report['dataset']}): the only real-env data behind this policy.",
        f"Policy: {how}",
        f"Real env: {s['episodes']} episodes of {report['task']} (reset seeds {report['seeds'][0]}.."
        f"{report['seeds'][-1]}, odd: floor plans never used in training), budget {cfg['task']['max_steps']} steps. "
        f"Rates with 95% Wilson intervals.", "",
        *SUMMARY_HEADER,
        summary_row(row, s),
    ]


def check_config(cfg: DictConfig) -> None:
    """Refuse a config this recipe cannot run with (a ConfigError of one line), before anything is built."""
    c = resolve(cfg)
    known = {"run", "out", "seed", "device", "num_threads", "progress", "steps", "batch", "horizon", "gamma", "lmbda",
             "actor_lr", "value_lr", "grad_clip", "context", "goal_offset", "reward", "bc_weight", "imagination",
             "observations", "checkpoint_every",
             "keep_checkpoints", "log_every", "eval", "task", "logger"}
    check_known_keys(c, known, CONFIG_FILE)
    for section, keys in (("reward", {"clearance_weight", "goal_weight", "speed_weight"}),
                          ("eval", {"episodes", "seed"})):
        check_known_keys(lookup(c, section, CONFIG_FILE), keys, CONFIG_FILE, prefix=f"{section}.")
    lr: Rule = number(0, strict=True, high=1.0)
    check_all(c, {
        "run": TEXT, "out": TEXT, "seed": integer(0, 2 ** 31 - 1), "num_threads": optional(integer(1, 1024)),
        "progress": BOOL, "steps": integer(1, 10_000_000), "batch": integer(1, MAX_IMAGINED_FRAMES),
        "horizon": integer(1, MAX_IMAGINED_FRAMES), "gamma": number(0, strict=True, high=1.0),
        "lmbda": number(0, strict=False, high=1.0), "actor_lr": lr, "value_lr": lr,
        "grad_clip": optional(number(0, strict=True)), "context": optional(integer(1, MAX_CONTEXT)),
        "reward.clearance_weight": number(0, strict=False), "reward.goal_weight": number(0, strict=False),
        "reward.speed_weight": FINITE, "bc_weight": number(0, strict=False), "imagination": BOOL,
        "observations": subset_of(OBSERVATION_KEYS), "checkpoint_every": integer(1, 10_000_000), "keep_checkpoints": integer(1, 1000),
        "log_every": integer(1, 10_000_000), "eval.episodes": integer(1, 10_000), "eval.seed": integer(0, 2 ** 31 - 1),
        "logger.backend": one_of("csv", "tensorboard"),
    }, CONFIG_FILE)
    check_device(c)
    if not c["observations"]:
        raise fail("observations", [], f"at least one of {', '.join(OBSERVATION_KEYS)}")
    if not c["imagination"] and c["bc_weight"] == 0:
        raise fail("imagination", False, "true, or bc_weight > 0 (without imagination behaviour cloning is all "
                                         "that trains the policy)")
    if c["batch"] * c["horizon"] > MAX_IMAGINED_FRAMES:
        raise ConfigError(f"config batch={c['batch']} x horizon={c['horizon']}: {c['batch'] * c['horizon']} imagined "
                          f"frames per update, expected at most {MAX_IMAGINED_FRAMES}")
    offset = c["goal_offset"]
    if not (isinstance(offset, list) and len(offset) == 2 and all(is_int(v) for v in offset)
            and 1 <= offset[0] <= offset[1] <= MAX_GOAL_OFFSET):
        raise fail("goal_offset", offset, f"[lo, hi], integers with 1 <= lo <= hi <= {MAX_GOAL_OFFSET}")
    check_goal_task(c, CONFIG_FILE, image_size=64, max_steps=100_000)
    check_output_folder(c["out"], TOOL, outputs=OUTPUTS)


if __name__ == "__main__":
    main()

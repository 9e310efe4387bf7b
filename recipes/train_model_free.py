"""A model-free baseline: PPO or SAC on the real goal task for a budget of real env steps, then the seeded evaluation.

    python recipes/train_model_free.py out=runs/model_free real_steps=16384
    python recipes/train_model_free.py out=runs/model_free_turn task=turn_goal real_steps=163840
    python recipes/train_model_free.py out=runs/sac_turn task=turn_goal real_steps=16384 algorithm=sac
    python recipes/train_model_free.py out=/tmp/model_free model_free=tiny      # a quick check that it runs

A torchrl `Collector` drives the real env (frames, flow and goal in the world model's convention, normalized
actions: `make_model_env`) with a stochastic image policy (`acvg_rl.agents.make_stochastic_policy`, a TanhNormal)
for `real_steps` steps, `frames_per_batch` at a time; each batch is fitted with torchrl's ClipPPOLoss on GAE
advantages (`ppo_epochs` passes of `minibatch` frames); with `algorithm=sac`, each batch goes into a replay buffer
of the last `sac.buffer_size` real steps and `sac.updates_per_batch` steps of torchrl's SACLoss (twin Q critics,
a learned temperature, SoftUpdate targets) follow, the first `sac.random_steps` real steps drawn at random. The reward is the env's own (metres gained toward the
goal, a bonus on success, a penalty on a collision). Every training episode resets on an even seed
(`acvg_rl.data.recorder.reset_seed(seed, "train", i)`); the evaluation's `eval.episodes` episodes are
`control_seeds(eval.seed, ...)`, odd: floor plans never used in training, the episodes of recipes/control.py and
recipes/train_policy.py. Each batch starts a fresh episode (the collector's reset_at_each_iter), so a checkpoint
between batches holds the whole training state and a resumed run is the run it continues.

Writes OUT/policy.pt, eval.json (the summary and `real_env_steps`, every step the collector drew), episodes.csv,
results.md, model_free_config.yaml and OUT/training/ (config.yaml, checkpoints/, logs/). Re-running the same
command resumes from the newest checkpoint (a larger real_steps trains on); a finished run only re-evaluates.
Every option is a hydra override; see configs/model_free.yaml.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torch.nn.utils import clip_grad_norm_
from torchrl.collectors import Collector
from torchrl.data import Categorical, LazyTensorStorage, ReplayBuffer, Unbounded
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import GymWrapper, TransformedEnv
from torchrl.envs.libs.gym import default_info_dict_reader
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import ClipPPOLoss, SACLoss, SoftUpdate
from torchrl.objectives.value import GAE
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from acvg_rl.agents import make_qvalue, make_stochastic_policy, make_value
from acvg_rl.config_rules import (check_known_keys, check_same_training, BOOL, TEXT, ConfigError, check_all,
                                  check_device, fail, first_line, integer, is_int, lookup, number, one_of, optional,
                                  resolve)
from acvg_rl.control import control_seeds, make_goal_env, run_episode, summarise
from acvg_rl.data.recorder import reset_seed
from acvg_rl.envs import NoRouteError
from acvg_rl.envs.ego_corridor import MAX_IMAGE_SIZE
from acvg_rl.control.config_check import check_goal_task
from acvg_rl.control.episodes import SUMMARY_HEADER, summary_row
from acvg_rl.reporting.output_folder import OutputFolder, check_output_folder
from acvg_rl.training.checkpoint import load_latest_checkpoint, save_checkpoint
from acvg_rl.training.setup import resolve_device
from acvg_rl.training.trainer import TrainingDiverged
from acvg_rl.world_model import ActionConvention, make_model_env

CONFIG_FILE = "configs/model_free.yaml"
TOOL = "train_model_free"
#: what the recipe writes into `out` (never over a file of these names it did not write)
#: training seeds in a row whose floor plans may have no usable route before the run stops
MAX_SKIPPED_PLANS = 100
OUTPUTS = ("policy.pt", "eval.json", "episodes.csv", "results.md", "model_free_config.yaml", "training")
#: the keys a checkpoint was trained with: a resume must keep them (real_steps and eval.* may change)
_SHARED_KEYS = ("algorithm", "seed", "image_size", "frames_per_batch", "lr", "gamma", "grad_clip", "task")
TRAINING_KEYS = {"ppo": _SHARED_KEYS + ("ppo_epochs", "minibatch", "clip_epsilon", "lmbda", "entropy_coef", "critic_coef"),
                 "sac": _SHARED_KEYS + ("sac",)}
ALGORITHMS = tuple(TRAINING_KEYS)
#: what SAC's replay buffer keeps of a real step: the observations, the action, and what followed it
TRANSITION_KEYS = ("frame", "flow", "goal", "action", ("next", "frame"), ("next", "flow"), ("next", "goal"),
                   ("next", "reward"), ("next", "done"), ("next", "terminated"))
MAX_REAL_STEPS = 100_000_000
#: real steps held at once (a batch and its copy in the minibatch buffer: ~0.3 MB a step at 64 px)
MAX_FRAMES_PER_BATCH = 16_384


@hydra.main(config_path="../configs", config_name="model_free", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    try:
        return train_model_free(cfg)
    except (ValueError, FileNotFoundError, TrainingDiverged) as e:  # a user's path or value: one line, no traceback
        raise SystemExit(f"error: {e}") from None


class TrainingResets(gym.Wrapper):
    """A goal env whose every reset takes the next seed of the training stream `training_seed(seed, i)`: even
    numbers, so no training episode is on the floor plan of an evaluation episode (`control_seeds`: odd). A seed
    whose floor plan has no route the task can use (`NoRouteError`) is passed over for the next one (`skipped`
    counts them); `next_index` counts every seed drawn, so a resume draws the same stream."""

    def __init__(self, env: gym.Env, seed: int, next_index: int = 0, max_skips: int = MAX_SKIPPED_PLANS) -> None:
        super().__init__(env)
        self.seed, self.next_index, self.max_skips, self.skipped = int(seed), int(next_index), int(max_skips), 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        if seed is not None:
            raise ValueError(f"TrainingResets: reset(seed={seed}): training resets take the training stream's seeds")
        for _ in range(self.max_skips):
            drawn = training_seed(self.seed, self.next_index)
            self.next_index += 1
            try:
                return self.env.reset(seed=drawn, options=options)
            except NoRouteError:
                self.skipped += 1
        raise RuntimeError(f"TrainingResets: {self.max_skips} training seeds in a row up to {drawn} drew floor plans "
                           f"with no usable route; check the task's parameters")


def training_seed(seed: int, index: int) -> int:
    """The reset seed of training episode `index`: the recorder's train seeds (even, never an evaluation seed)."""
    return reset_seed(seed, "train", index)


def action_convention(env_low: torch.Tensor, env_high: torch.Tensor) -> ActionConvention:
    """The convention of recipes/control.py's real env: normalized action = raw / the env's Box high."""
    high = env_high.reshape(-1)
    return ActionConvention(tuple(map(float, high)), tuple(map(float, env_low.reshape(-1) / high)),
                            tuple(map(float, high / high)))


def make_training_env(image_size: int, task: dict, seed: int) -> tuple[TransformedEnv, TrainingResets]:
    """The real goal env of `make_goal_env` (the same info read into each step), resetting on the training seeds,
    in the world model's convention (`make_model_env`); and its `TrainingResets`, whose `next_index` a resume sets."""
    task = dict(task)
    env_id = task.pop("id")
    resets = TrainingResets(gym.make(env_id, image_size=int(image_size), **task), seed)
    env = GymWrapper(resets)
    env.set_info_dict_reader(default_info_dict_reader(
        ["success", "collided", "plan_seed"],
        spec={"success": Categorical(2, shape=(), dtype=torch.bool),
              "collided": Categorical(2, shape=(), dtype=torch.bool),
              "plan_seed": Unbounded(shape=(), dtype=torch.int64)}))
    space = env.action_spec.space
    return make_model_env(env, action_convention(space.low, space.high), int(image_size)), resets


def train_model_free(cfg: DictConfig) -> dict:
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    check_config(cfg)  # every key's type and range, the task, and whether `out` may be written, before anything
    if cfg.num_threads:
        torch.set_num_threads(int(cfg.num_threads))
    device = resolve_device(cfg.device)
    out = Path(cfg.out)
    task = OmegaConf.to_container(cfg.task, resolve=True)

    # 1. The real env (training seeds), the stochastic policy; PPO's value, loss and GAE, or SAC's twin Q critics,
    # loss, target updates and replay buffer.
    torch.manual_seed(cfg.seed)
    env, resets = make_training_env(cfg.image_size, task, cfg.seed)
    policy = make_stochastic_policy(cfg.image_size, env.action_spec).to(device)
    sac = cfg.algorithm == "sac"
    if sac:
        critic = make_qvalue(cfg.image_size, env.action_spec.shape[-1]).to(device)
        loss_module = SACLoss(policy, critic, num_qvalue_nets=2, loss_function="l2", action_spec=env.action_spec,
                              alpha_init=cfg.sac.alpha_init)
        loss_module.make_value_estimator(gamma=cfg.gamma)
        target_update = SoftUpdate(loss_module, tau=cfg.sac.tau)
        buffer = ReplayBuffer(storage=LazyTensorStorage(cfg.sac.buffer_size, device=device),
                              batch_size=cfg.sac.batch_size)
    else:
        critic = make_value(cfg.image_size).to(device)
        advantage = GAE(gamma=cfg.gamma, lmbda=cfg.lmbda, value_network=critic, average_gae=False)
        loss_module = ClipPPOLoss(policy, critic, clip_epsilon=cfg.clip_epsilon, entropy_coeff=cfg.entropy_coef,
                                  critic_coeff=cfg.critic_coef, normalize_advantage=True)
        buffer = ReplayBuffer(storage=LazyTensorStorage(cfg.frames_per_batch, device=device),
                              sampler=SamplerWithoutReplacement(), batch_size=cfg.minibatch)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.lr)

    # 2. Resume from the newest checkpoint, or claim `out` and start.
    resolved = resolve(cfg)
    keys = TRAINING_KEYS[cfg.algorithm]
    trained_with = {k: resolved[k] for k in keys}
    ckpt_dir = out / "training" / "checkpoints"
    found = load_latest_checkpoint(ckpt_dir)
    start, iteration, episodes, next_index, rng = 0, 0, 0, 0, None
    if found is not None:
        state, path = found
        saved = {"algorithm": "ppo", **state["trained_with"]}  # checkpoints from before SAC record no algorithm
        check_same_training(saved, trained_with, keys, path)
        policy.load_state_dict(state["policy"])
        if sac:  # the critics (SACLoss holds its own copies), their targets, the temperature; the replay buffer
            loss_module.load_state_dict(state["loss"])
            load_replay_buffer(buffer, ckpt_dir, int(state["real_env_steps"]))
        else:
            critic.load_state_dict(state["value"])
        optimizer.load_state_dict(state["optimizer"])
        start, iteration, episodes = int(state["real_env_steps"]), int(state["iteration"]), int(state["episodes"])
        next_index, rng = int(state["next_reset_index"]), state["rng"]
        print(f"resumed from {path} (real step {start} of {cfg.real_steps})")
        if start > cfg.real_steps:
            raise ConfigError(f"config real_steps={cfg.real_steps}: {path} is already at real step {start}; "
                              f"expected real_steps >= {start}")
    else:
        folder = OutputFolder.claim(out, TOOL, outputs=OUTPUTS)
        (folder.staging / "training").mkdir()
        (folder.staging / "training" / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        folder.commit()  # `out` now records training/ as this tool's: a re-run may resume into it

    def checkpoint() -> None:
        state = {"real_env_steps": real_env_steps, "iteration": iteration, "episodes": episodes,
                 "next_reset_index": resets.next_index, "policy": policy.state_dict(),
                 "optimizer": optimizer.state_dict(), "rng": torch.get_rng_state(), "trained_with": trained_with}
        state.update(critics(loss_module) if sac else {"value": critic.state_dict()})
        if sac:  # the buffer first, named by its real step: a checkpoint never points at a buffer not yet written
            save_replay_buffer(buffer, ckpt_dir, real_env_steps)
        save_checkpoint(ckpt_dir, state, keep=cfg.keep_checkpoints)
        if sac:
            prune_replay_buffers(ckpt_dir)

    # 3. PPO on the real env: every batch a fresh episode on the next training seed, `ppo_epochs` passes of
    # minibatches over it with GAE recomputed before each pass. SAC: the batch into the replay buffer, then
    # `sac.updates_per_batch` updates on minibatches drawn from it.
    real_env_steps = start
    random_steps = max(0, cfg.sac.random_steps - start) if sac else 0
    collector = None if start == cfg.real_steps else Collector(
        env, policy, frames_per_batch=cfg.frames_per_batch, total_frames=cfg.real_steps - start,
        init_random_frames=random_steps, reset_at_each_iter=True, policy_device=device, env_device="cpu",
        storing_device=device, auto_register_policy_transforms=False)  # the policy keeps no state between steps
    resets.next_index = next_index  # the collector's own first reset is redone by its first batch's
    if collector is not None:
        if rng is not None:
            torch.set_rng_state(rng)
        logger = get_logger(cfg.logger.backend, logger_name=str(out / "training"), experiment_name="logs")
        bar = tqdm(total=cfg.real_steps, initial=start, desc="real steps", disable=not cfg.progress)
        for batch in collector:
            real_env_steps += batch.numel()
            iteration += 1
            episodes += episodes_begun(batch)
            check_training_seeds(batch.get("plan_seed"))
            if sac:
                buffer.extend(batch.reshape(-1).select(*TRANSITION_KEYS))
                scalars = sac_update(loss_module, target_update, optimizer, buffer, cfg)
            else:
                scalars = ppo_update(batch, advantage, loss_module, optimizer, buffer, cfg)
            scalars |= batch_outcomes(batch)
            if not all(map(math.isfinite, scalars.values())):
                raise TrainingDiverged(f"training diverged at real step {real_env_steps}: {scalars}; lower lr or "
                                       f"set grad_clip (the newest checkpoint is in {ckpt_dir})")
            collector.update_policy_weights_()
            if iteration % cfg.log_every == 0 or real_env_steps == cfg.real_steps:
                for name, v in scalars.items():
                    logger.log_scalar(name, v, step=real_env_steps)
                bar.set_postfix(reward=f"{scalars['reward_mean']:.3g}", success=f"{scalars['success_rate']:.2f}")
            bar.update(batch.numel())
            if iteration % cfg.checkpoint_every == 0 or real_env_steps == cfg.real_steps:
                checkpoint()
        collector.shutdown()
        bar.close()
    env.close()
    if real_env_steps != cfg.real_steps:
        raise RuntimeError(f"the collector drew {real_env_steps} real env steps, expected {cfg.real_steps}")

    # 4. The policy's deterministic action (the squashed mean) on the evaluation episodes of recipes/control.py.
    policy = policy.cpu().eval()
    convention = action_convention(*env_box(env))
    kwargs = {k: v for k, v in task.items() if k != "id"}
    eval_env = make_model_env(make_goal_env(cfg.image_size, task["id"], **kwargs), convention, cfg.image_size)
    seeds = control_seeds(cfg.eval.seed, cfg.eval.episodes)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        results = [run_episode(eval_env, policy, seed) for seed in
                   tqdm(seeds, desc="real episodes", disable=not cfg.progress, leave=False)]
    eval_env.close()
    summary = summarise(results)

    # 5. Results: written into a staging folder, then moved into `out` (only over files this tool wrote).
    report = {"real_env_steps": real_env_steps, "real_steps": cfg.real_steps, "iterations": iteration,
              "training_episodes": episodes, "training_resets": resets.next_index,
              "training_seeds": f"acvg_rl.data.recorder.reset_seed({cfg.seed}, 'train', i) for i < {resets.next_index}",
              "task": cfg.task.id, "seeds": seeds, "summary": summary, "config": resolved}
    folder = OutputFolder.claim(out, TOOL, outputs=OUTPUTS)
    torch.save({"kind": "model_free", "algorithm": cfg.algorithm, "policy": policy.state_dict(),
                **(critics(loss_module.cpu()) if sac else {"value": critic.cpu().state_dict()}),
                "image_size": cfg.image_size,
                **convention.as_record(), "keys": list(policy.in_keys), "real_env_steps": real_env_steps},
               folder.staging / "policy.pt")
    (folder.staging / "eval.json").write_text(json.dumps(report, indent=1))
    with open(folder.staging / "episodes.csv", "w", newline="") as f:
        rows = [r.row() for r in results]
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (folder.staging / "results.md").write_text("\n".join(format_results(report)) + "\n")
    (folder.staging / "model_free_config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    folder.commit()
    print("\n".join(["", *format_results(report), "", f"numbers {out / 'eval.json'}, {out / 'episodes.csv'}"]))
    return report


def env_box(env: TransformedEnv) -> tuple[torch.Tensor, torch.Tensor]:
    """The base env's action Box (the robot's units), below make_model_env's normalization."""
    space = env.base_env.action_spec.space
    return space.low, space.high


def gradient_step(loss_module, optimizer: torch.optim.Optimizer, losses, terms: tuple[str, ...],
                  grad_clip: float | None) -> torch.Tensor:
    """One optimizer step on the sum of `losses[terms]`, the gradient clipped at `grad_clip` (None: not);
    returns the gradient norm before clipping."""
    optimizer.zero_grad()
    sum(losses[t] for t in terms).backward()
    norm = clip_grad_norm_(loss_module.parameters(), grad_clip or math.inf)
    optimizer.step()
    return norm


def ppo_update(batch, advantage: GAE, loss_module: ClipPPOLoss, optimizer: torch.optim.Optimizer,
               buffer: ReplayBuffer, cfg: DictConfig) -> dict[str, float]:
    """`ppo_epochs` passes over `batch` in minibatches (each pass a fresh permutation); the last pass's mean losses."""
    steps = cfg.frames_per_batch // cfg.minibatch
    for _ in range(cfg.ppo_epochs):
        with torch.no_grad():
            advantage(batch)
        buffer.empty()
        buffer.extend(batch.reshape(-1))
        sums: dict[str, float] = {}
        for _ in range(steps):
            losses = loss_module(buffer.sample())
            norm = gradient_step(loss_module, optimizer, losses, ("loss_objective", "loss_critic", "loss_entropy"),
                                 cfg.grad_clip)
            for name in ("loss_objective", "loss_critic", "loss_entropy", "entropy", "kl_approx", "clip_fraction"):
                sums[name] = sums.get(name, 0.0) + losses[name].item()
            sums["grad_norm"] = sums.get("grad_norm", 0.0) + norm.item()
    return {name: v / steps for name, v in sums.items()}


def sac_update(loss_module: SACLoss, target_update: SoftUpdate, optimizer: torch.optim.Optimizer,
               buffer: ReplayBuffer, cfg: DictConfig) -> dict[str, float]:
    """`sac.updates_per_batch` SAC steps (actor, twin critics and temperature together; the targets' soft update
    after each) on minibatches drawn uniformly from the replay buffer; their mean losses."""
    steps = cfg.sac.updates_per_batch
    sums: dict[str, float] = {}
    for _ in range(steps):
        losses = loss_module(buffer.sample())
        norm = gradient_step(loss_module, optimizer, losses, ("loss_actor", "loss_qvalue", "loss_alpha"), cfg.grad_clip)
        target_update.step()
        for name in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
            sums[name] = sums.get(name, 0.0) + losses[name].item()
        sums["grad_norm"] = sums.get("grad_norm", 0.0) + norm.item()
    return {name: v / steps for name, v in sums.items()}


def critics(loss_module: SACLoss) -> dict:
    """SAC's critics as saved: the loss module's state (its twin Q networks, their targets and the temperature)."""
    return {"loss": loss_module.state_dict()}


def replay_buffer_file(ckpt_dir: Path, real_env_steps: int) -> Path:
    """The replay buffer that goes with the checkpoint at `real_env_steps` (beside the checkpoints)."""
    return ckpt_dir / f"replay_buffer_{real_env_steps:010d}.pt"


def save_replay_buffer(buffer: ReplayBuffer, ckpt_dir: Path, real_env_steps: int) -> None:
    """The buffer's rows (plain tensors) and its writer's cursor, written atomically: torch.load(weights_only=True)
    reads it back, so a resume unpickles no code."""
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    path = replay_buffer_file(ckpt_dir, real_env_steps)
    rows = buffer.storage[:len(buffer)]
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"real_env_steps": real_env_steps, "rows": rows.to_dict(), "writer": buffer.writer.state_dict()}, tmp)
    tmp.replace(path)


def load_replay_buffer(buffer: ReplayBuffer, ckpt_dir: Path, real_env_steps: int) -> None:
    """Refill `buffer` as it was at the checkpoint of `real_env_steps`; a missing or foreign file: one line."""
    path = replay_buffer_file(ckpt_dir, real_env_steps)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the replay buffer of the checkpoint at real step {real_env_steps} is "
                                f"missing; SAC cannot resume without it (start a new `out`)")
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)
        rows = TensorDict(record["rows"], batch_size=[len(record["rows"]["action"])])
        if int(record["real_env_steps"]) != real_env_steps:
            raise ValueError(f"holds real step {record['real_env_steps']}")
    except Exception as e:  # noqa: BLE001 - whatever a damaged file raises, it is one line here
        raise ValueError(f"{path}: not the replay buffer of the checkpoint at real step {real_env_steps} "
                         f"({first_line(str(e)) or type(e).__name__})") from None
    buffer.extend(rows.to(buffer.storage.device))
    buffer.writer.load_state_dict(record["writer"])


def prune_replay_buffers(ckpt_dir: Path) -> None:
    """Remove the replay buffers of this recipe's checkpoints but the newest (each holds up to sac.buffer_size steps)."""
    for old in sorted(ckpt_dir.glob("replay_buffer_*.pt"))[:-1]:
        old.unlink()


def episodes_begun(batch) -> int:
    """The episodes a batch drove (at least one step of each): its first, and one after every end but its last."""
    return 1 + int(batch.get(("next", "done")).reshape(-1)[:-1].sum())


def batch_outcomes(batch) -> dict[str, float]:
    """The batch's mean reward per step, and of its episodes that ended, the share that succeeded."""
    done = batch.get(("next", "done")).reshape(-1)
    ended = int(done.sum())
    success = int(batch.get(("next", "success")).reshape(-1)[done].sum()) if ended else 0
    return {"reward_mean": batch.get(("next", "reward")).mean().item(), "episodes_ended": float(ended),
            "success_rate": success / ended if ended else 0.0}


def check_training_seeds(plan_seeds: torch.Tensor) -> None:
    """Every floor plan a training batch drove on has an even seed: none is an evaluation episode's."""
    odd = plan_seeds[plan_seeds % 2 == 1]
    if odd.numel():
        raise RuntimeError(f"a training episode ran on floor plan {int(odd[0])}, an odd (evaluation) seed")


def format_results(report: dict) -> list[str]:
    """results.md: how much real data the agent trained on and how it did on the evaluation episodes."""
    cfg, s = report["config"], report["summary"]
    name = cfg["algorithm"].upper()
    if cfg["algorithm"] == "sac":
        sac = cfg["sac"]
        method = (f"torchrl's SACLoss (twin Q critics, learned temperature from {sac['alpha_init']}, targets' soft "
                  f"update tau {sac['tau']}, gamma {cfg['gamma']}), {sac['updates_per_batch']} updates of "
                  f"minibatches of {sac['batch_size']} per batch from a replay buffer of {sac['buffer_size']} "
                  f"steps, the first {sac['random_steps']} real steps at random")
    else:
        method = (f"torchrl's ClipPPOLoss (clip {cfg['clip_epsilon']}, entropy {cfg['entropy_coef']}) on GAE "
                  f"advantages (gamma {cfg['gamma']}, lambda {cfg['lmbda']}), {cfg['ppo_epochs']} epochs of "
                  f"minibatches of {cfg['minibatch']}")
    return [
        f"# A model-free baseline ({name} on the real env)", "",
        f"{name} trained on {report['real_env_steps']} real env steps of {report['task']} ({report['iterations']} "
        f"batches of {cfg['frames_per_batch']}, {report['training_episodes']} training episodes on even reset "
        f"seeds); {method}, the env's own reward.",
        f"Real env: {s['episodes']} episodes (reset seeds {report['seeds'][0]}..{report['seeds'][-1]}, odd: floor "
        f"plans never used in training), budget {cfg['task']['max_steps']} steps, the policy's deterministic "
        f"action. Rates with 95% Wilson intervals.", "",
        *SUMMARY_HEADER,
        summary_row(f"{name} ({report['real_env_steps']} real steps)", s),
    ]


def check_config(cfg: DictConfig) -> None:
    """Refuse a config this recipe cannot run with (a ConfigError of one line), before anything is built."""
    c = resolve(cfg)
    known = {"out", "seed", "device", "num_threads", "progress", "image_size", "real_steps", "frames_per_batch",
             "algorithm", "ppo_epochs", "minibatch", "lr", "clip_epsilon", "gamma", "lmbda", "entropy_coef",
             "critic_coef", "grad_clip", "sac", "checkpoint_every", "keep_checkpoints", "log_every", "eval", "task",
             "logger"}
    check_known_keys(c, known, CONFIG_FILE)
    check_known_keys(lookup(c, "eval", CONFIG_FILE), {"episodes", "seed"}, CONFIG_FILE, prefix="eval.")
    check_known_keys(lookup(c, "sac", CONFIG_FILE), {"buffer_size", "batch_size", "updates_per_batch", "tau",
                                                      "alpha_init", "random_steps"}, CONFIG_FILE, prefix="sac.")
    check_all(c, {
        "out": TEXT, "seed": integer(0, 2 ** 31 - 1), "num_threads": optional(integer(1, 1024)), "progress": BOOL,
        "real_steps": integer(1, MAX_REAL_STEPS), "frames_per_batch": integer(2, MAX_FRAMES_PER_BATCH),
        "ppo_epochs": integer(1, 1000), "minibatch": integer(2, MAX_FRAMES_PER_BATCH),
        "lr": number(0, strict=True, high=1.0), "clip_epsilon": number(0, strict=True, high=1.0),
        "gamma": number(0, strict=True, high=1.0), "lmbda": number(0, strict=False, high=1.0),
        "entropy_coef": number(0, strict=False), "critic_coef": number(0, strict=True),
        "grad_clip": optional(number(0, strict=True)), "checkpoint_every": integer(1, 10_000_000),
        "keep_checkpoints": integer(1, 1000), "log_every": integer(1, 10_000_000),
        "eval.episodes": integer(1, 10_000), "eval.seed": integer(0, 2 ** 31 - 1),
        "algorithm": one_of(*ALGORITHMS), "sac.buffer_size": integer(1, MAX_REAL_STEPS),
        "sac.batch_size": integer(1, MAX_FRAMES_PER_BATCH), "sac.updates_per_batch": integer(1, 10_000_000),
        "sac.tau": number(0, strict=True, high=1.0), "sac.alpha_init": number(0, strict=True),
        "sac.random_steps": integer(0, MAX_REAL_STEPS),
        "logger.backend": one_of("csv", "tensorboard"),
    }, CONFIG_FILE)
    size = c.get("image_size")
    if not (is_int(size) and 8 <= size <= MAX_IMAGE_SIZE and size % 8 == 0):
        raise fail("image_size", size, f"a multiple of 8 in [8, {MAX_IMAGE_SIZE}]")
    check_device(c)
    steps, per_batch = c["real_steps"], c["frames_per_batch"]
    if steps % per_batch:
        raise fail("real_steps", steps, f"a multiple of frames_per_batch={per_batch} (e.g. "
                                        f"{-(-steps // per_batch) * per_batch})")
    if c["algorithm"] == "sac" and c["sac"]["random_steps"] % per_batch:
        raise fail("sac.random_steps", c["sac"]["random_steps"], f"a multiple of frames_per_batch={per_batch}")
    if c["frames_per_batch"] % c["minibatch"]:
        raise fail("minibatch", c["minibatch"], f"a divisor of frames_per_batch={c['frames_per_batch']}")
    check_goal_task(c, CONFIG_FILE, image_size=c["image_size"], max_steps=100_000)
    check_output_folder(c["out"], TOOL, outputs=OUTPUTS)


if __name__ == "__main__":
    main()

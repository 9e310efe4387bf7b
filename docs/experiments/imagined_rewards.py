"""What the imagination rewards: the planning reward per imagined step of fixed drivers, the model's actor and
trained policies, from the same real contexts of the world model's training data (what train_policy learns from).

    python docs/experiments/imagined_rewards.py RUN_DIR [POLICY_DIR ...] [--contexts 64] [--horizon 30]

Rows: stopped (the training range's lowest speed), straight at half and full speed, full speed turning left, the actor's closed loop, and each
policy.pt (recipes/train_policy.py's). Columns: the mean reward per step over the first 10 steps (train_policy's
default horizon) with the reward of configs/policy.yaml (GoalViewReward + 0.5 x ForwardSpeedReward), then the
clearance term alone at steps 1, 5, 10, 20 and 30, and the mean forward speed (normalized).
Contexts: K=5 real frames with hindsight goals 10..45 steps later, drawn with a fixed seed.
"""

import argparse

import torch
from tensordict.nn import TensorDictModule

import acvg_rl
from acvg_rl.agents import load_policy
from acvg_rl.control import ForwardSpeedReward, GoalViewReward
from acvg_rl.data.dataset import make_replay_buffer
from acvg_rl.world_model import ContextSampler, ImaginationEnv
from acvg_rl.world_model.env import imagined_actor_policy

CLEARANCE_STEPS = (1, 5, 10, 20, 30)


class ConstantAction(torch.nn.Module):
    """A driver that ignores what it sees: the same normalized action at every step."""

    def __init__(self, action: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("action", action)

    def forward(self, frame: torch.Tensor) -> torch.Tensor:
        return self.action.expand(*frame.shape[:-3], -1)


CONTEXT, GOAL_OFFSET = 5, (10, 45)


def imagined_rewards(run: str, policies: list[str], contexts: int = 64, horizon: int = 30, seed: int = 0) -> list[dict]:
    """One row per driver: its name, the mean planning reward per step over 10 steps, the mean clearance term at
    each step of `horizon`, and its mean normalized forward speed, all from the same `contexts` real contexts."""
    torch.manual_seed(seed)
    model = acvg_rl.load_world_model(run)
    buffer = make_replay_buffer(acvg_rl.run_dataset(run), "train", batch_size=contexts,
                                slice_len=CONTEXT + GOAL_OFFSET[1], model_inputs=False)
    sampler = ContextSampler(buffer, context=CONTEXT, goal_offset=GOAL_OFFSET)
    starts = sampler(contexts).rename_key_("context", "state")
    planning = ImaginationEnv(model, context_source=sampler, reward=[GoalViewReward(), ForwardSpeedReward(0.5)])
    clearance = ImaginationEnv(model, context_source=sampler, reward=[GoalViewReward(goal_weight=0.0)])
    low, high = planning.action_spec.space.low, planning.action_spec.space.high
    drivers = {name: TensorDictModule(ConstantAction(torch.tensor(a)), ["frame"], ["action"]) for name, a in (
        ("stopped", [float(low[0]), 0.0]), ("straight, half speed", [float(high[0]) / 2, 0.0]),
        ("straight, full speed", [float(high[0]), 0.0]), ("full speed, turning left", [float(high[0]), float(high[1])]))}
    drivers["the actor's closed loop"] = imagined_actor_policy(model)
    for path in policies:
        drivers[f"policy {path}"] = load_policy(path).policy
    rows = []
    with torch.no_grad():
        for name, driver in drivers.items():
            short = planning.rollout(10, driver, tensordict=planning.reset(starts.clone()), auto_reset=False)
            long = clearance.rollout(horizon, driver, tensordict=clearance.reset(starts.clone()), auto_reset=False)
            rows.append({"driver": name, "reward": short.get(("next", "reward")).mean().item(),
                         "clearance": long.get(("next", "reward")).mean(0).reshape(-1).tolist(),
                         "speed": long.get("action")[..., 0].mean().item()})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("policies", nargs="*")
    p.add_argument("--contexts", type=int, default=64)
    p.add_argument("--horizon", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = imagined_rewards(args.run, args.policies, args.contexts, args.horizon, args.seed)
    steps = [t for t in CLEARANCE_STEPS if t <= args.horizon]
    print(f"{args.contexts} real contexts of {args.run}'s train split, horizon {args.horizon}\n")
    print("| driver | reward / step (steps 1-10) | clearance at steps " + ", ".join(map(str, steps))
          + " | forward speed (normalized, mean) |")
    print("|---|---:|---|---:|")
    for r in rows:
        shown = ", ".join(f"{r['clearance'][t - 1]:.3f}" for t in steps)
        print(f"| {r['driver']} | {r['reward']:.3f} | {shown} | {r['speed']:.2f} |")


if __name__ == "__main__":
    main()

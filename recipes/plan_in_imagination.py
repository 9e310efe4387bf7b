"""Plan in imagination: model-predictive control with CEM inside a world model.

  1. build a world model (random weights, or --checkpoint: a dict whose "model" entry is its state_dict);
  2. take a real context window of K frames and actions from the EgoCorridor simulator (random frames
     if the simulator is unavailable), and a goal frame: what the robot saw after turning for a while;
  3. wrap the model as a TorchRL env whose reward is the negative MSE of each imagined frame to the goal;
  4. let torchrl's CEMPlanner choose every action (re-planning each step) and report the imagined cost,
     next to the cost of simply holding the last action.

    python recipes/plan_in_imagination.py --model acvg --image-size 64 --steps 5
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.modules.planners import CEMPlanner

from acvg_rl.data.episode import ROAM_ACTION_NORMALIZERS
from acvg_rl.data.transforms import flow_maps, frames_to_float
from acvg_rl.evaluation.loading import model_from_record
from acvg_rl.models import MODEL_NAMES
from acvg_rl.world_model import build_world_model
from acvg_rl.world_model import ImaginationEnv
from acvg_rl.world_model.model_file import ModelFileError, read_model_file


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", default="acvg", choices=MODEL_NAMES)
    p.add_argument("--checkpoint", default=None, help="a run's model.pt (recipes/train_acvg.py), or any torch file with {'model': state_dict}")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--widths", default="32,64,128", help="encoder widths, comma-separated")
    p.add_argument("--context", type=int, default=5, help="K context frames")
    p.add_argument("--context-source", default="auto", choices=("auto", "sim", "random"),
                   help="EgoCorridor simulator (auto: when it can be imported) or random frames")
    p.add_argument("--steps", type=int, default=5, help="actions to plan (imagined MPC steps)")
    p.add_argument("--horizon", type=int, default=4, help="CEM planning horizon")
    p.add_argument("--candidates", type=int, default=64)
    p.add_argument("--top-k", type=int, default=8)
    p.add_argument("--optim-steps", type=int, default=4)
    p.add_argument("--action-bound", type=float, default=2.2, help="normalized action bound")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    return p.parse_args(argv)


def make_context(image_size: int, k: int, steps: int, seed: int, source: str = "auto"
                 ) -> tuple[TensorDict, torch.Tensor, str]:
    """A context (batch [K]: "frame", "flow", "action" normalized) and a goal frame [3, H, W]."""
    normalizers = torch.tensor(ROAM_ACTION_NORMALIZERS)
    EgoCorridorEnv = None
    if source != "random":
        try:
            from acvg_rl.envs.ego_corridor import EgoCorridorEnv
        except ImportError:
            if source == "sim":
                raise
    if EgoCorridorEnv is None:  # no simulator: random frames, a random goal
        g = torch.Generator().manual_seed(seed)
        frames = torch.rand(k, 3, image_size, image_size, generator=g) * 2 - 1
        context = TensorDict({"frame": frames, "flow": flow_maps(frames, time_dim=0),
                              "action": torch.zeros(k, 2)}, batch_size=[k])
        return context, torch.rand(3, image_size, image_size, generator=g) * 2 - 1, "random"
    sim = EgoCorridorEnv(image_size=image_size, num_pedestrians=0)
    frame, _ = sim.reset(seed=seed)
    drive, turn = [0.1, 0.0], [0.05, 1.0]  # m/s, rad/s: go straight, then curve left to make the goal
    frames, actions = [frame], []
    for t in range(k + steps):
        actions.append(drive if t < k else turn)
        frame, *_ = sim.step(actions[-1])
        frames.append(frame)
    to_float = lambda f: frames_to_float(torch.from_numpy(np.stack(f)).permute(0, 3, 1, 2))  # noqa: E731
    context_frames = to_float(frames[:k])
    context = TensorDict({
        "frame": context_frames,
        "flow": flow_maps(context_frames, time_dim=0),
        "action": torch.tensor(actions[:k], dtype=torch.float32) / normalizers,
    }, batch_size=[k])
    return context, to_float(frames[-1:])[0], "EgoCorridor"


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    torch.manual_seed(args.seed)
    device = torch.device(args.device)

    checkpoint = torch.load(args.checkpoint, map_location=device, weights_only=True) if args.checkpoint else {}
    if "model_name" in checkpoint:  # a run's model.pt (recipes/train_acvg.py) says how it was built: checked
        try:
            checkpoint = read_model_file(args.checkpoint)
        except ModelFileError as e:
            raise SystemExit(f"error: {e}") from None
        model = model_from_record(checkpoint, device)
        args.model, args.image_size = checkpoint["model_name"], checkpoint["image_size"]
    else:
        widths = tuple(int(w) for w in args.widths.split(","))
        model = build_world_model(args.model, image_size=args.image_size, action_dim=2, widths=widths).to(device)
        if checkpoint:
            model.load_state_dict(checkpoint["model"])
        model.eval()

    context, goal, source = make_context(args.image_size, args.context, args.steps, args.seed,
                                           args.context_source)
    context, goal = context.to(device), goal.to(device)

    def reward(frame: torch.Tensor) -> torch.Tensor:  # closeness to the goal frame
        return -(frame - goal).pow(2).mean(dim=(-3, -2, -1))

    # batch_size=[]: torchrl's planners need unbatched specs; they expand the state over candidates.
    env = ImaginationEnv(model, context, batch_size=[], action_bound=args.action_bound, reward_fn=reward,
                         device=device)
    planner = CEMPlanner(env, planning_horizon=args.horizon, optim_steps=args.optim_steps,
                         num_candidates=args.candidates, top_k=args.top_k)

    start = time.perf_counter()
    with torch.no_grad():
        planned = env.rollout(args.steps, planner, auto_reset=True, break_when_any_done=False)
        held = model.rollout(context, args.steps + 1, action_mode="fixed")
    seconds = time.perf_counter() - start

    actions = planned["action"]
    cost = -planned["next", "reward"].sum().item()
    held_cost = -reward(held["frame"][1:]).sum().item()
    convention = model.action_convention  # a run's model.pt records its normalizers; else RoAM's
    normalizers = torch.tensor(convention.normalizers if convention else ROAM_ACTION_NORMALIZERS, device=device)
    print(f"model={args.model} image={args.image_size} context={source} K={args.context} "
          f"candidates={args.candidates} horizon={args.horizon} ({seconds:.1f}s)")
    print("step   v (norm)   w (norm)   v (m/s)  w (rad/s)")
    for t, a in enumerate(actions):
        v, w = a.tolist()
        pv, pw = (a * normalizers).tolist()
        print(f"{t:4d} {v:10.3f} {w:10.3f} {pv:9.3f} {pw:10.3f}")
    print(f"imagined cost (sum of MSE to goal): planned {cost:.4f}, holding a_(K-1) {held_cost:.4f}")
    return {"actions": actions.cpu(), "cost": cost, "held_cost": held_cost, "context": source}


if __name__ == "__main__":
    main()

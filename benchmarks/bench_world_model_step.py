"""The world model's step through TensorDictModules vs plain tensor calls of the same networks.

    python benchmarks/bench_world_model_step.py [--batch 16] [--size 64] [--horizon 20] [--repeats 15] [--write]

The cpu-preset ACVG (generator + actor), batch 16, 64x64, K=5 context frames, a 20-step closed-loop rollout
under torch.inference_mode, one thread. Two paths, interleaved, medians over the repeats:

- `tdm`: `ACVGWorldModel.rollout`, whose every step is `WorldModelStep` (the generator's and the actor's
  `td_module()`s: what the imagination env runs);
- `plain`: the same rollout written with direct `generator.step` / `actor.step` tensor calls (the code
  path before the two were unified), kept here only as the reference.

Both give the same frames bit for bit (checked). `--write` replaces the "TensorDictModule step vs plain step"
section of benchmarks/results.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from acvg_rl.data.transforms import flow_maps
from acvg_rl.world_model import ACVGWorldModel, build_world_model
from results_page import write_section

HERE = Path(__file__).resolve().parent
CPU_PRESET = OmegaConf.load(HERE.parent / "configs" / "preset" / "cpu.yaml")
K = 5
SECTION = "TensorDictModule step vs plain step"


def plain_rollout(wm: ACVGWorldModel, context: TensorDict, horizon: int) -> torch.Tensor:
    """Closed-loop frames [B, T, 3, H, W] with direct tensor calls of the generator and actor."""
    return plain_rollout_tensors(wm, context["frame"], context["flow"], context["action"], horizon)


def plain_rollout_tensors(wm: ACVGWorldModel, frames: torch.Tensor, flows: torch.Tensor, actions: torch.Tensor,
                          horizon: int) -> torch.Tensor:
    """`plain_rollout` from the context's frames, flows and actions [B, K, ...] as plain tensors."""
    b = frames.shape[0]
    gen, act = wm.generator.init_state(b, frames.device), wm.actor.init_state(b, frames.device)
    for t in range(frames.shape[1] - 1):
        gen = wm.generator.observe(frames[:, t], flows[:, t], actions[:, t], gen)
        act = wm.actor.observe(actions[:, t], act)
    frame, flow, action = frames[:, -1], flows[:, -1], actions[:, -1]
    out = []
    for _ in range(horizon):
        x_next, latent, gen = wm.generator.step(frame, flow, action, gen)
        action, act = wm.actor.step(action, latent, act)
        frame, flow = x_next, x_next - frame
        out.append(x_next)
    return torch.stack(out, 1)


def measure(args) -> dict:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    wm = build_world_model("acvg", args.size, 2, **OmegaConf.to_container(CPU_PRESET.model.kwargs)).eval()
    frames = torch.rand(args.batch, K, 3, args.size, args.size) * 2 - 1
    context = TensorDict(frame=frames, flow=flow_maps(frames), action=torch.rand(args.batch, K, 2),
                         batch_size=[args.batch, K])
    paths = {"tdm": lambda: wm.rollout(context, args.horizon)["frame"],
             "plain": lambda: plain_rollout(wm, context, args.horizon)}
    times = {name: [] for name in paths}
    with torch.inference_mode():
        ref = paths["plain"]()
        same = torch.equal(paths["tdm"](), ref)
        for _ in range(2):  # warm-up
            for fn in paths.values():
                fn()
        for _ in range(args.repeats):
            for name, fn in paths.items():
                tic = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - tic)
    med = {name: statistics.median(ts) * 1e3 for name, ts in times.items()}
    return {"median_ms": med, "bitwise_equal": same, "overhead": med["tdm"] / med["plain"] - 1.0}


def table(result: dict, args) -> str:
    med = result["median_ms"]
    rows = [f"## {SECTION} (bench_world_model_step.py)", "",
            f"A {args.horizon}-step closed-loop rollout of the cpu-preset ACVG (generator + actor), batch {args.batch}, "
            f"{args.size}x{args.size}, K={K}, torch.inference_mode, one thread; median of {args.repeats} interleaved "
            f"repeats after a warm-up.", "",
            "| path | ms / rollout | ms / step |", "|---|---:|---:|"]
    for name, label in (("tdm", "`rollout`: each step through `WorldModelStep` (generator and actor `td_module()`s)"),
                        ("plain", "reference: direct `generator.step` / `actor.step` tensor calls")):
        rows.append(f"| {label} | {med[name]:.1f} | {med[name] / args.horizon:.2f} |")
    rows += ["", f"**TensorDictModule path: {100 * result['overhead']:+.1f}%** vs the plain calls "
             f"(frames bitwise equal: {result['bitwise_equal']}). Measured {time.strftime('%Y-%m-%d')}, "
             f"{platform.machine()}, 2 logical CPUs shared with other jobs, torch {torch.__version__}.", "",
             "Before the step was unified (commit c253534: tensor calls packed into TensorDicts by hand), the same "
             "benchmark gave 1272.0 vs 1238.8 ms (+2.7%). A step costs ~60 ms of convolutions; the TensorDict "
             "layer is well under a millisecond of it, inside the noise of this shared machine, so the hot loop "
             "keeps the TensorDictModule path.", "",
             "Reproduce:", "", "```", "python benchmarks/bench_world_model_step.py", "```", ""]
    return "\n".join(rows)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--horizon", type=int, default=20)
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--write", action="store_true")
    p.add_argument("--results-dir", type=Path, default=HERE, help="where --write puts results.md and the JSON")
    args = p.parse_args(argv)
    result = measure(args)
    text = table(result, args)
    print(text)
    if args.write:
        args.results_dir.mkdir(parents=True, exist_ok=True)
        write_section(args.results_dir / "results.md", text)
        (args.results_dir / "results_world_model_step.json").write_text(json.dumps(
            {"batch": args.batch, "size": args.size, "horizon": args.horizon, "repeats": args.repeats, **result},
            indent=1))
    return result


if __name__ == "__main__":
    main()

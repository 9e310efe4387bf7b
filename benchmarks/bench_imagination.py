"""Imagination speed: closed-loop rollouts of the cpu-preset ACVG, frames per second and batch-1 latency.

    python benchmarks/bench_imagination.py [--threads 1] [--repeats 15] [--batches 1 16 64] [--compile] [--write]
    python benchmarks/bench_imagination.py --device cuda --write   # the speed table on a GPU (no CPU levers)
    python benchmarks/bench_imagination.py --quick          # few repeats, a smoke run

The model is `build_world_model("acvg", 64, 2, **cpu preset model.kwargs)` (configs/preset/cpu.yaml), in
eval mode; each measurement is `model.rollout(context, 20)` from a K=5 context (frame, flow, action
[B, 5, ...]) under `torch.inference_mode`: the last context step and 19 more, 20 predicted frames. Medians
over repeats (interleaved per batch size) after warm-up, spread = max - min.

Two tables:
- speed: predicted frames/s (B * 20 / rollout time) at batch 1, 16 and 64 and the batch-1 latency, for
  fp32 vs bf16 autocast and NCHW vs channels_last;
- levers at batch 1, each against the path the library runs (fp32, channels_last), measured in the same
  process: the former per-step TensorDictModule path, plain tensor calls, every convolution routed to oneDNN
  (PyTorch's heuristic sends batch-1 3x3 convolutions of <= 20480 input values to its im2col kernel),
  flush-denormal, a second thread, the content and motion encoders run one by one instead of as one grouped
  convolution per stage, and (`--compile`) torch.compile with inductor's freezing.

Every variant's frames are compared with the fp32 NCHW rollout (max |difference| in the tables).
`--write` replaces the "Imagination" section of benchmarks/results.md and writes results_imagination.json.
With `--device cuda` the speed table is measured on the GPU (times after `torch.cuda.synchronize`; the levers,
which are the CPU's, are skipped) into its own section, "Imagination on CUDA", and results_imagination_cuda.json.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import statistics
import sys
import time
import types
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from acvg_rl.data.transforms import flow_maps  # noqa: E402
from acvg_rl.world_model import ACVGWorldModel, build_world_model  # noqa: E402
from bench_world_model_step import plain_rollout, plain_rollout_tensors  # noqa: E402
from machine import check_device, device_header, synchronize  # noqa: E402
from results_page import write_section  # noqa: E402

CPU_PRESET = OmegaConf.load(HERE.parent / "configs" / "preset" / "cpu.yaml")
K, T, SIZE = 5, 20, 64
SECTION = "## Imagination (bench_imagination.py)"
TARGET_MS = 50.0
VARIANTS = {"fp32": (None, False), "fp32+cl": (None, True), "bf16": (torch.bfloat16, False),
            "bf16+cl": (torch.bfloat16, True)}


def make_model(channels_last: bool, device: str | torch.device = "cpu") -> ACVGWorldModel:
    torch.manual_seed(0)
    wm = build_world_model("acvg", SIZE, 2, **OmegaConf.to_container(CPU_PRESET.model.kwargs)).eval()
    with torch.no_grad():  # a trained-looking warp head (it starts at zero: copy-last), so the warp does work
        wm.generator.decoder.head.weight.normal_(0, 0.02)
    wm = wm.to(device)
    return wm.to(memory_format=torch.channels_last) if channels_last else wm


def make_context(batch: int) -> TensorDict:
    g = torch.Generator().manual_seed(batch)
    frames = torch.rand(batch, K, 3, SIZE, SIZE, generator=g) * 2 - 1
    return TensorDict(frame=frames, flow=flow_maps(frames), action=torch.rand(batch, K, 2, generator=g) * 2 - 1,
                      batch_size=[batch, K])


def tdm_rollout(wm: ACVGWorldModel, context: TensorDict, horizon: int) -> torch.Tensor:
    """The former per-step path (before WorldModelStep.transition): copy the state, set the action, run the
    generator's and the actor's TensorDictModules on selected sub-tensordicts, select the next state, and
    stack per-step TensorDicts. Closed loop; frames [B, T, 3, H, W]."""
    step = wm.step_module()
    state = wm.init_state(context)
    outputs = [state.select(*wm._prediction_keys())]
    for _ in range(horizon - 1):
        td = state.copy()
        td.set("action", state.get("action_pred"))
        work = td.select(*step._generator_in)
        step.generator(work)
        nxt = work.get("next")
        nxt.set("flow", nxt.get("frame") - td.get("frame"))
        nxt.set("held_action", td.get("held_action"))
        actor_td = td.select(*step._actor_in)
        actor_td.set(("next", "latent"), nxt.get("latent"))
        step.actor(actor_td)
        nxt.set("action_pred", actor_td.get(("next", "action_pred")))
        nxt.set("actor", actor_td.get(("next", "actor")))
        td.update({"next": nxt})
        state = td.get("next").select(*wm.state_keys)
        outputs.append(state.select(*wm._prediction_keys()))
    return torch.stack(outputs, 1)["frame"]


def route_convs_to_onednn(wm: ACVGWorldModel) -> ACVGWorldModel:
    """A copy whose every Conv2d calls torch.mkldnn_convolution directly (inference only)."""
    wm = copy.deepcopy(wm)

    def forward(self, x):
        return torch.mkldnn_convolution(x, self.weight, self.bias, self.padding, self.stride, self.dilation, self.groups)
    for m in wm.modules():
        if isinstance(m, torch.nn.Conv2d):
            m.forward = types.MethodType(forward, m)
    return wm


def compiled(wm: ACVGWorldModel) -> ACVGWorldModel:
    """A copy whose generator and actor forwards are torch.compile'd (inductor, freezing: weights folded in)."""
    import torch._inductor.config as inductor_config
    inductor_config.freezing = True
    wm = copy.deepcopy(wm)
    wm.generator.forward = torch.compile(wm.generator.forward, dynamic=False)
    wm.actor.forward = torch.compile(wm.actor.forward, dynamic=False)
    return wm


class _ClosedLoop(torch.nn.Module):
    """The whole closed loop as one module of plain tensors (what `traced` traces)."""

    def __init__(self, wm: ACVGWorldModel, horizon: int) -> None:
        super().__init__()
        self.wm, self.horizon = wm, horizon

    def forward(self, frames: torch.Tensor, flows: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return plain_rollout_tensors(self.wm, frames, flows, actions, self.horizon)


def traced(wm: ACVGWorldModel, context: TensorDict, horizon: int):
    """The closed-loop rollout from `context`'s shapes traced with TorchScript (`torch.jit.trace`, the loop
    unrolled, one graph per batch size and horizon) and frozen (the weights folded in): fp32 only, since the
    same graph traced under bf16 autocast crashed when run (torch 2.14, this CPU). Built in about a second.
    -> fn(context) -> predicted frames [B, horizon, 3, H, W]."""
    import warnings

    inputs = (context["frame"], context["flow"], context["action"])
    with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchScript's deprecation and tracer warnings
        module = torch.jit.freeze(torch.jit.trace(_ClosedLoop(wm, horizon).eval(), inputs, check_trace=False))
    return lambda ctx: module(ctx["frame"], ctx["flow"], ctx["action"])


def autocast(dtype, device_type: str = "cpu"):
    return torch.autocast(device_type, dtype=dtype) if dtype is not None else contextlib.nullcontext()


def sample_paths(paths: dict, repeats: int, warmup: int = 2, device: torch.device = torch.device("cpu")) -> dict:
    """{name: fn} -> {name: [seconds of each repeat]}, interleaved, after `warmup` rounds."""
    times = {name: [] for name in paths}
    for _ in range(warmup):
        for fn in paths.values():
            fn()
    for _ in range(repeats):
        for name, fn in paths.items():
            synchronize(device)
            tic = time.perf_counter()
            fn()
            synchronize(device)
            times[name].append(time.perf_counter() - tic)
    return times


def time_paths(paths: dict, repeats: int, warmup: int = 2, device: torch.device = torch.device("cpu")) -> dict:
    """{name: fn} -> {name: (median s, spread s)}, interleaved."""
    return {name: (statistics.median(ts), max(ts) - min(ts))
            for name, ts in sample_paths(paths, repeats, warmup, device).items()}


def max_diff(a: torch.Tensor, b: torch.Tensor) -> float:
    return (a.float() - b.float()).abs().max().item()


def measure_speed(args) -> list[dict]:
    device = torch.device(args.device)
    models = {cl: make_model(cl, device) for cl in (False, True)}
    rows = []
    for batch in args.batches:
        ctx = make_context(batch).to(device)
        ref = models[False].rollout(ctx, T)["frame"]
        paths, diffs = {}, {}
        for name, (dtype, cl) in VARIANTS.items():
            def fn(wm=models[cl], dtype=dtype):
                with autocast(dtype, device.type):
                    return wm.rollout(ctx, T)["frame"]
            paths[name] = fn
            diffs[name] = max_diff(fn(), ref)
        repeats = args.repeats if batch <= 16 else max(3, args.repeats // 3)
        for name, (median, spread) in time_paths(paths, repeats, 1 if batch > 16 else 2, device).items():
            rows.append(dict(batch=batch, variant=name, ms=1e3 * median, spread_ms=1e3 * spread,
                             frames_per_s=batch * T / median, max_diff=diffs[name], repeats=repeats))
            print(f"batch {batch:3d} {name:8s} {1e3 * median:8.1f} ms (spread {1e3 * spread:.1f}) "
                  f"{batch * T / median:8.1f} frames/s  max|diff| {diffs[name]:.1e}", flush=True)
    return rows


def measure_levers(args) -> list[dict]:
    base_nchw, base = make_model(False), make_model(True)
    ctx = make_context(1)
    ref = base_nchw.rollout(ctx, T)["frame"]
    onednn = route_convs_to_onednn(base)
    separate = copy.deepcopy(base)
    separate.generator.grouped_encoders = False
    paths = {
        "separate": lambda: separate.rollout(ctx, T)["frame"],
        "library": lambda: base.rollout(ctx, T)["frame"],
        "tdm": lambda: tdm_rollout(base, ctx, T),
        "plain": lambda: plain_rollout(base, ctx, T),
        "nchw": lambda: base_nchw.rollout(ctx, T)["frame"],
        "onednn": lambda: onednn.rollout(ctx, T)["frame"],
    }
    tic = time.perf_counter()
    script = traced(base, ctx, T)
    print(f"TorchScript: {time.perf_counter() - tic:.1f} s to trace and freeze", flush=True)
    paths["torchscript"] = lambda: script(ctx)
    if args.compile:
        fast = compiled(base)
        tic = time.perf_counter()
        fast.rollout(ctx, T)
        print(f"torch.compile: {time.perf_counter() - tic:.0f} s to compile", flush=True)
        paths["compile"] = lambda: fast.rollout(ctx, T)["frame"]
    diffs = {name: max_diff(fn(), ref) for name, fn in paths.items()}
    timed = time_paths(paths, args.repeats)
    # Levers that change process-wide settings: measured right after, against the library path again.
    threads = torch.get_num_threads()
    for name, setup, undo in (("denormal", lambda: torch.set_flush_denormal(True), lambda: torch.set_flush_denormal(False)),
                              ("threads", lambda: torch.set_num_threads(threads + 1), lambda: torch.set_num_threads(threads))):
        if name == "threads" and (args.quick or (os.cpu_count() or 1) <= threads):
            continue  # a second thread on a machine whose other cores are busy waits on them: seconds per rollout
        setup()
        diffs[name] = max_diff(base.rollout(ctx, T)["frame"], ref)
        timed[name] = time_paths({name: paths["library"]}, args.repeats)[name]
        undo()
        timed[f"library_after_{name}"] = time_paths({"x": paths["library"]}, args.repeats)["x"]
    labels = {
        "library": "**the library** (`rollout`, fp32, channels_last): `WorldModelStep.transition`, keys resolved once",
        "separate": "the content and motion encoders run one by one (`grouped_encoders=False`, before 2026-12-17)",
        "tdm": "former per-step path: state copy + TensorDictModule calls + select + TensorDict stack",
        "plain": "plain tensor calls (`generator.step` / `actor.step`, no TensorDict at all)",
        "nchw": "NCHW instead of channels_last",
        "onednn": "every conv routed to oneDNN (`torch.mkldnn_convolution`, no im2col fallback)",
        "compile": "`torch.compile` (inductor, freezing) of the generator and actor forwards",
        "torchscript": "the whole closed loop traced with TorchScript and frozen (`torch.jit.trace` + "
                       "`torch.jit.freeze`, about a second to build; fp32: under bf16 autocast it crashed)",
        "denormal": "`torch.set_flush_denormal(True)`",
        "threads": f"{threads + 1} threads instead of {threads}",
    }
    rows = []
    for name, label in labels.items():
        if name not in timed:
            continue
        against = timed.get(f"library_after_{name}", timed["library"])[0]
        median, spread = timed[name]
        rows.append(dict(lever=name, label=label, ms=1e3 * median, spread_ms=1e3 * spread,
                         speedup=against / median, library_ms=1e3 * against, max_diff=diffs[name]))
        print(f"lever {name:9s} {1e3 * median:7.1f} ms (spread {1e3 * spread:.1f})  x{against / median:.2f} "
              f"vs {1e3 * against:.1f}  max|diff| {diffs[name]:.1e}", flush=True)
    return rows


def report(args, speed: list[dict], levers: list[dict], header: str) -> str:
    b1 = {r["variant"]: r for r in speed if r["batch"] == 1}
    best = min(b1.values(), key=lambda r: r["ms"]) if b1 else None
    cuda = args.device.startswith("cuda")
    lines = [SECTION.replace("Imagination", "Imagination on CUDA") if cuda else SECTION, "",
             f"{header}. `rollout(context, {T})` (closed loop, K={K} context frames, {T} predicted) of the "
             f"cpu-preset ACVG at {SIZE}x{SIZE}, `torch.inference_mode`, {args.threads} thread(s); median of "
             f"{args.repeats} interleaved repeats after warm-up (batch 64: a third of them), spread = max - min. "
             "max |diff|: largest difference of the predicted frames from the fp32 NCHW rollout.", "",
             "| batch | variant | ms / 20-frame rollout | spread | frames / s | max \\|diff\\| |",
             "|---:|---|---:|---:|---:|---:|"]
    lines += [f"| {r['batch']} | {r['variant']} | {r['ms']:.1f} | {r['spread_ms']:.1f} | {r['frames_per_s']:.0f} | "
              f"{r['max_diff']:.1e} |" for r in speed]
    if best is not None:
        ok = "meets" if best["ms"] < TARGET_MS else "misses"
        lines += ["", f"**Batch-1 latency of a 20-frame prediction: {best['ms']:.1f} ms ({best['variant']})**; the "
                  f"issue's target is under {TARGET_MS:.0f} ms: it {ok} it."]
    if levers:
        lines += ["", f"Levers at batch 1 (each against the library path measured in the same run; "
                  f"{args.repeats} interleaved repeats):", "",
                  "| lever | ms / rollout | spread | speed-up vs the library path | max \\|diff\\| |",
                  "|---|---:|---:|---:|---:|"]
        lines += [f"| {r['label']} | {r['ms']:.1f} | {r['spread_ms']:.1f} | {r['speedup']:.2f}x | {r['max_diff']:.1e} |"
                  for r in levers]
    lines += ["", f"Reproduce: `python benchmarks/bench_imagination.py{' --device cuda' if cuda else ''} --write` "
              "(all benchmarks: `python benchmarks/run_all.py`)", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--batches", nargs="+", type=int, default=[1, 16, 64])
    p.add_argument("--compile", action="store_true", help="also measure torch.compile (tens of seconds to compile)")
    p.add_argument("--no-levers", action="store_true", help="only the speed table")
    p.add_argument("--quick", action="store_true", help="3 repeats and no thread lever: a smoke run")
    p.add_argument("--device", default="cpu", help="cpu or cuda (the speed table only; its own section and JSON)")
    p.add_argument("--results-dir", type=Path, default=HERE, help="where --write puts results.md and the JSON")
    p.add_argument("--write", action="store_true", help="update results.md and write results_imagination.json")
    args = p.parse_args(argv)
    if args.quick:
        args.repeats = 3
    device = check_device(args.device)
    torch.set_num_threads(args.threads)
    header = device_header(device, args.threads)
    with torch.inference_mode():
        speed = measure_speed(args)
        levers = [] if args.no_levers or device.type == "cuda" else measure_levers(args)
    text = report(args, speed, levers, header + (" (--quick: few repeats)" if args.quick else ""))
    print(text)
    result = {"header": header, "quick": args.quick, "threads": args.threads, "repeats": args.repeats,
              "speed": speed, "levers": levers}
    if args.write:
        args.results_dir.mkdir(parents=True, exist_ok=True)
        write_section(args.results_dir / "results.md", text)
        name = "results_imagination_cuda.json" if device.type == "cuda" else "results_imagination.json"
        (args.results_dir / name).write_text(json.dumps(result, indent=1))
        print(f"wrote {text.splitlines()[0]!r} of {args.results_dir / 'results.md'} and {name}")
    return result


if __name__ == "__main__":
    main()

"""Planning speed: one MPC decision, each candidate encoded apart (the baseline) against the shared first step,
fp32 against bf16 autocast.

    python benchmarks/bench_planning.py [--threads 1] [--decisions 40] [--planner cem] [--compile] [--profile] [--write]

One decision of `acvg_rl.control.MPCPolicy` (warm the model up on the last K real frames, then torchrl's CEM
or MPPI planner inside the `ImaginationEnv`, with its default goal-view and forward-speed rewards), with the
planner settings of `configs/control.yaml`'s `mpc` section (K, horizon, candidates, top k, optimisation
steps, temperature) and the cpu-preset ACVG of `bench_imagination.py` (64x64). The baseline encodes every
candidate's first imagined step apart (`Generator.encode_shared_rows = False`, a copy of the model) and runs the
actor at every imagined step ("actor run": the plan never reads it); the others encode the step the candidates
share once (the default) and, without the actor prior, plan with the generator alone (`MPCPolicy`'s default). Policies with `autocast_dtype=None` (the
control recipe's `precision=fp32`) and torch.bfloat16 (`precision=bf16`; `auto` picks it on CPUs with
AVX512-BF16 or AMX), timed in turns, decision by decision, each carrying its own K-frame history; medians after
warm-up, spread 10th-90th percentile. "carried warm-up" steps the last decision's state once instead of warming
up over K-1 frames (`warm_start="carry"`); "actor prior, half" plans with the actor prior at half the optimisation
steps (half the imagined frames: the compute at which the prior is compared in docs/control.md); "NCHW weights" is
"fp32" with the model's weights NCHW instead of channels_last (`load_world_model(..., channels_last=False)`, the
control recipe's `channels_last=false`); with --compile,
"compiled step" runs the carried warm-up with the generator's step compiled by torch.compile (inductor, frozen
weights: `MPCPolicy(compile=True)`, the control recipe's `mpc.compile=true`; compiled during the warm-up decisions,
not timed). The bf16
variants run only where the CPU computes bf16 natively (AVX512-BF16 or AMX). `--write` saves results_planning.json and regenerates benchmarks/results.md.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path
from unittest import mock

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from acvg_rl.control import MPCPolicy  # noqa: E402
from acvg_rl.control import mpc as mpc_module  # noqa: E402
from acvg_rl.training.setup import cpu_has_fast_bf16  # noqa: E402
from bench_imagination import make_model  # noqa: E402
from machine import command_line, machine_info  # noqa: E402
from results_page import report  # noqa: E402
from timing import percentiles_ms  # noqa: E402

CONTROL = OmegaConf.load(HERE.parent / "configs" / "control.yaml")
#: the keys of configs/control.yaml's `mpc` section that set the planner's search
PLANNER_KEYS = ("context", "horizon", "candidates", "top_k", "optim_steps", "temperature")
#: the variant the others are compared with: fp32, every candidate's first imagined step encoded apart, and the
#: actor run at every imagined step though no plan reads it
BASELINE = "fp32, every candidate encoded, actor run"
#: the variants that plan with the actor run at every imagined step (the planner's model before it left it out)
WITH_ACTOR = (BASELINE, "fp32, actor run")


def observations(n: int, size: int = 64) -> list[TensorDict]:
    """n random observations in the model's convention: "frame" and "goal" float [3, size, size] in [-1, 1]."""
    g = torch.Generator().manual_seed(0)
    return [TensorDict(frame=torch.rand(3, size, size, generator=g) * 2 - 1,
                       goal=torch.rand(3, size, size, generator=g) * 2 - 1) for _ in range(n)]


def operator_shares(policy: MPCPolicy, history: TensorDict, decisions: int = 10, top: int = 6) -> dict[str, float]:
    """The share of the operators' own CPU time (torch.profiler) of the `top` costliest operators, over `decisions`
    decisions of `policy`: where a decision's time goes."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for obs in observations(decisions):
            td = obs.clone().update(history)
            policy(td)
            history = td.get("next").select("mpc")
    ops = [(e.key, e.self_cpu_time_total) for e in prof.key_averages()]
    total = sum(t for _, t in ops)
    return {key: t / total for key, t in sorted(ops, key=lambda o: -o[1])[:top]}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1, help="the control recipe's default num_threads is 1")
    p.add_argument("--decisions", type=int, default=40)
    p.add_argument("--warmup", type=int, default=6)
    p.add_argument("--planner", default="cem", choices=["cem", "mppi"])
    p.add_argument("--compile", action="store_true",
                   help="also time the carried warm-up with the generator's step compiled (torch.compile, inductor)")
    p.add_argument("--profile", action="store_true",
                   help="also profile the carried warm-up: the share of each costliest operator's CPU time")
    p.add_argument("--results-dir", type=Path, default=HERE, help="where --write puts the JSON and results.md")
    p.add_argument("--write", action="store_true", help="save results_planning.json and regenerate results.md")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    wm = make_model(True)
    every_row = copy.deepcopy(wm)
    every_row.generator.encode_shared_rows = False
    mpc = {k: v for k, v in OmegaConf.to_container(CONTROL.mpc).items() if k in PLANNER_KEYS}
    half = {**mpc, "optim_steps": max(1, mpc["optim_steps"] // 2)}  # half the imagined steps per decision
    carry = {**mpc, "warm_start": "carry"}
    nchw = make_model(False)  # load_world_model(..., channels_last=False): NCHW weights
    variants = {BASELINE: (every_row, None, "none", mpc), "fp32, actor run": (wm, None, "none", mpc),
                "fp32": (wm, None, "none", mpc),
                "fp32, NCHW weights": (nchw, None, "none", mpc),
                "fp32, carried warm-up": (wm, None, "none", carry), "fp32, actor prior, half": (wm, None, "actor", half)}
    if args.compile:  # the control recipe's mpc.compile=true: the generator's step through inductor, frozen weights
        variants["fp32, carried warm-up, compiled step"] = (wm, None, "none", {**carry, "compile": True})
        variants["fp32, actor prior, carried warm-up, compiled step"] = (wm, None, "actor", {**carry, "compile": True})
    if cpu_has_fast_bf16():  # emulated elsewhere, many times slower: not a variant anyone would run
        variants.update({"bf16": (wm, torch.bfloat16, "none", mpc),
                         "bf16, carried warm-up": (wm, torch.bfloat16, "none", carry),
                         "bf16, actor prior, half": (wm, torch.bfloat16, "actor", half)})
    policies = {}
    for name, (model, dtype, prior, settings) in variants.items():
        with mock.patch.object(mpc_module, "planning_model", (lambda m, p, c=False: m) if name in WITH_ACTOR else
                               mpc_module.planning_model):
            policies[name] = MPCPolicy(model, args.planner, autocast_dtype=dtype, prior=prior, **settings)
    history = {name: policy.history_spec().zero() for name, policy in policies.items()}  # an episode's start
    times: dict[str, list[float]] = {name: [] for name in policies}
    for i, obs in enumerate(observations(args.warmup + args.decisions)):
        for name, policy in policies.items():
            td = obs.clone().update(history[name])
            tic = time.perf_counter()
            policy(td)
            if i >= args.warmup:
                times[name].append(time.perf_counter() - tic)
            history[name] = td.get("next").select("mpc")
    rows = {name: percentiles_ms(ts) for name, ts in times.items()}
    result = {"machine": machine_info(args.threads), "command": command_line(), "fast_bf16": cpu_has_fast_bf16(),
              "decisions": args.decisions, "planner": args.planner, "mpc": mpc, "rows": rows,
              "baseline": BASELINE, "speedup": rows[BASELINE]["median_ms"] / min(r["median_ms"] for r in rows.values())}
    if args.profile:
        name = "fp32, carried warm-up"
        result["profile"] = {"variant": name, "shares": operator_shares(policies[name], history[name])}
    report("planning", result, args.results_dir if args.write else None)
    return result


if __name__ == "__main__":
    main()

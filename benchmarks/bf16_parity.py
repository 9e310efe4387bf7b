"""Quality parity of bf16 autocast: the same training run in float32 and in bf16, compared on held-out frames.

    python benchmarks/bf16_parity.py [--seeds 0 1 2] [--iterations 300] [--windows 64] [--write]

For each seed, trains ACVG-fa's generator phase with the train recipe (cpu preset, embedded data) twice from the
same seed, `precision=fp32 channels_last=false` and `precision=bf16 channels_last=true` (what
`precision=auto` picks on a CPU with AVX512-BF16 or AMX), one thread each, then scores both float32 models
on the same held-out test windows (K=5 -> T=20, last action held): L1 and SSIM of the predicted frames. The
issue's criterion: bf16 within 2% of fp32 in both, per seed. An experiment, not a CI test (it trains models).
`--write` replaces the "bf16 quality parity" section of benchmarks/results.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from datetime import date
from pathlib import Path

import torch
from omegaconf import OmegaConf

from results_page import write_section

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## bf16 quality parity (bf16_parity.py)"
VARIANTS = {"fp32": ["precision=fp32", "channels_last=false"], "bf16": ["precision=bf16", "channels_last=true"]}
K, T = 5, 20


def stale_reason(run_dir: Path, seed: int, iterations: int) -> str | None:
    """Why a finished run in run_dir is not the run asked for (another seed, length or cpu preset), or None."""
    ran = OmegaConf.load(run_dir / "config.yaml")
    preset = OmegaConf.load(ROOT / "configs" / "preset" / "cpu.yaml")
    if ran.seed != seed or ran.phases.generator.iterations != iterations:
        return f"seed {ran.seed}, {ran.phases.generator.iterations} iterations"
    if ran.horizon != preset.horizon:
        return f"horizon {ran.horizon} (the cpu preset's is {preset.horizon})"
    for key, value in preset.model.kwargs.items():
        if key in ran.model.kwargs and ran.model.kwargs[key] != value:
            return f"model.kwargs.{key}={ran.model.kwargs[key]} (the cpu preset's is {value})"
    return None


def train(run_dir: Path, seed: int, iterations: int, overrides: list[str]) -> None:
    if (run_dir / "model.pt").exists():  # a finished run of the same setup is scored again, not retrained
        reason = stale_reason(run_dir, seed, iterations)
        if reason:
            raise SystemExit(f"error: {run_dir} holds a run of another setup ({reason}); pass --runs NEW_DIR")
        return
    cmd = [sys.executable, str(ROOT / "recipes" / "train_acvg.py"), "model=acvg_fa", f"seed={seed}",
           f"phases.generator.iterations={iterations}", f"run_dir={run_dir}", "eval.enabled=false",
           "record.enabled=false", "num_threads=1", "health_every=0", *overrides]
    done = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"error: training {run_dir} failed:\n{done.stderr[-2000:]}")


def score(run_dir: Path, windows: int) -> dict[str, float]:
    """Mean L1 and SSIM of the held-action rollout over the first `windows` test windows (float32)."""
    from acvg_rl.data.dataset import iter_windows
    from acvg_rl.evaluation.loading import load_run_model
    from acvg_rl.evaluation.metrics import ssim

    model, _ = load_run_model(run_dir)
    dataset = OmegaConf.load(run_dir / "config.yaml").data.dataset_dir
    l1, ss = [], []
    with torch.no_grad():
        for w in iter_windows(dataset, "test", window=K + T, batch_size=16, max_windows=windows):
            pred = model.rollout(w[:, :K].select("frame", "flow", "action"), T, "fixed")["frame"]
            l1.append((pred - w[:, K:]["frame"]).abs().mean(dim=(1, 2, 3, 4)))
            ss.append(ssim(pred, w[:, K:]["frame"]).mean(1))
    return {"l1": torch.cat(l1).mean().item(), "ssim": torch.cat(ss).mean().item()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--windows", type=int, default=64)
    parser.add_argument("--runs", default="runs/bf16_parity")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for seed in args.seeds:
        got = {}
        for name, overrides in VARIANTS.items():
            run_dir = ROOT / args.runs / f"seed{seed}_{name}"
            train(run_dir, seed, args.iterations, overrides)
            got[name] = score(run_dir, args.windows)
        rel = {m: (got["bf16"][m] - got["fp32"][m]) / got["fp32"][m] for m in ("l1", "ssim")}
        rows.append({"seed": seed, **{f"{n}_{m}": got[n][m] for n in got for m in ("l1", "ssim")},
                     **{f"rel_{m}": v for m, v in rel.items()}})
        print(json.dumps(rows[-1]), flush=True)
    ok = all(abs(r["rel_l1"]) <= 0.02 and abs(r["rel_ssim"]) <= 0.02 for r in rows)
    model = OmegaConf.load(ROOT / args.runs / f"seed{args.seeds[0]}_fp32" / "config.yaml").model.kwargs
    preset = (f"widths {'/'.join(map(str, model.widths))}, ConvLSTM {model.convlstm_channels}"
              if "widths" in model else "the model's default widths")
    lines = [SECTION, "",
             f"ACVG-fa, generator phase, {args.iterations} iterations of the cpu preset ({preset}) on the embedded data, per seed "
             f"trained twice by the train recipe: fp32 NCHW vs bf16 autocast + channels_last (one thread each); both "
             f"scored in float32 on the first {args.windows} held-out windows (K={K} -> T={T}, last action held). "
             f"Measured {date.today().isoformat()}, torch {torch.__version__}.", "",
             "| seed | L1 fp32 | L1 bf16 | L1 change | SSIM fp32 | SSIM bf16 | SSIM change |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {r['seed']} | {r['fp32_l1']:.4f} | {r['bf16_l1']:.4f} | {100 * r['rel_l1']:+.2f}% | "
              f"{r['fp32_ssim']:.4f} | {r['bf16_ssim']:.4f} | {100 * r['rel_ssim']:+.2f}% |" for r in rows]
    outside = [f"seed {r['seed']} {m.upper()} {100 * r[f'rel_{m}']:+.2f}% (bf16 "
               f"{'better' if (r[f'rel_{m}'] < 0) == (m == 'l1') else 'worse'})"
               for r in rows for m in ("l1", "ssim") if abs(r[f"rel_{m}"]) > 0.02]
    # how far fp32 runs of different seeds land apart: the scale a 2% criterion is read against
    spread = {m: (max(r[f"fp32_{m}"] for r in rows) - min(r[f"fp32_{m}"] for r in rows))
              / (sum(r[f"fp32_{m}"] for r in rows) / len(rows)) for m in ("l1", "ssim")}
    verdict = "yes" if ok else "no: " + ", ".join(outside)
    lines += ["", f"**Within 2% in L1 and SSIM for every seed: {verdict}.**", "",
              f"For scale: the fp32 runs of the {len(rows)} seeds span {100 * spread['l1']:.1f}% in L1 and "
              f"{100 * spread['ssim']:.1f}% in SSIM (max - min over their mean).", "",
              "Reproduce: `python benchmarks/bf16_parity.py --write` (trains 2 x 3 short runs one after the other at one "
              "thread: about 55 minutes on the 2-core Intel machine beside another job; `--runs DIR` for a fresh set, "
              "since runs already there are scored, not retrained)", ""]
    print("\n".join(lines))
    if args.write:
        write_section(ROOT / "benchmarks" / "results.md", "\n".join(lines))


if __name__ == "__main__":
    main()

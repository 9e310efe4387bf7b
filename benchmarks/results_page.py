"""benchmarks/results.md, generated from the results_*.json of a folder: per benchmark, the ratios against a
baseline measured in the same run, the command, the machine and the date.

    python benchmarks/results_page.py [--results-dir benchmarks]

Every benchmark's `--write` saves its JSON through `save`, which regenerates the page; so does run_all.py.
A benchmark whose JSON is absent gets a line saying so, never numbers from elsewhere.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from machine import describe

HERE = Path(__file__).resolve().parent
TITLE = "# Benchmark results"


def _x(baseline: float, value: float | None) -> str:
    """The speed-up of `value` over `baseline` (both times), or a dash when it was not measured."""
    return "—" if value is None else f"{baseline / value:.2f}x"


def training_step(r: dict) -> list[str]:
    cuda = "gpu" in r["machine"]
    memory = "peak_gpu_mib" if cuda else "peak_rss_mib"
    groups: dict[tuple, dict] = {}
    for row in r["rows"]:
        groups.setdefault((row["model"], row["size"], row["phase"]), {})[row["variant"]] = row
    lines = ["Baseline: the fp32 NCHW step of the same model, size and phase, timed in turns with the others. "
             "Speed-up = baseline seconds / the variant's. One step: batch 8, K=5, T=10, the phase's rollout, "
             "losses (with the discriminator's), backward and Adam steps; `cpu` is the cpu preset's model, "
             "`official` the official code's widths.", "",
             f"| model | size | phase | fp32 NCHW s / step | fp32 channels_last | bf16 + channels_last | "
             f"peak {'GPU memory' if cuda else 'RSS'} MiB, fp32 -> bf16+cl |",
             "|---|---:|---|---:|---:|---:|---:|"]
    for (model, size, phase), v in groups.items():
        base = v["fp32"]["seconds"]
        mem = (f"{v['fp32'][memory]:.0f} -> {v['bf16+cl'][memory]:.0f}"
               if memory in v["fp32"] and memory in v.get("bf16+cl", {}) else "—")
        lines.append(f"| {model} | {size} | {phase} | {base:.3f} | {_x(base, v.get('fp32+cl', {}).get('seconds'))} | "
                     f"{_x(base, v.get('bf16+cl', {}).get('seconds'))} | {mem} |")
    ceiling = r.get("ceiling_gflops")
    if ceiling:
        lines += ["", "This machine's ceiling (a 3x3, 128 -> 128 convolution on [8, 128, 32, 32], forward + "
                  "backward): " + ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in ceiling.items()) + "."]
    return lines


def imagination(r: dict) -> list[str]:
    rows: dict[int, dict] = {}
    for row in r["speed"]:
        rows.setdefault(row["batch"], {})[row["variant"]] = row
    lines = ["Baseline: the fp32 NCHW rollout at the same batch size, timed in turns with the others. "
             "`rollout(context, 20)` of the cpu preset's ACVG at 64x64 (closed loop, K=5 context frames, 20 "
             "predicted), `torch.inference_mode`; at batch 1 the time is the latency of a 20-frame prediction.", "",
             "| batch | fp32 NCHW ms / rollout | fp32 NCHW frames / s | fp32 channels_last | bf16 | "
             "bf16 + channels_last | fastest: frames / s |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for batch, v in rows.items():
        base = v["fp32"]["ms"]
        fastest = max(v.values(), key=lambda row: row["frames_per_s"])
        lines.append(f"| {batch} | {base:.1f} | {v['fp32']['frames_per_s']:.0f} | "
                     + " | ".join(_x(base, v.get(name, {}).get("ms")) for name in ("fp32+cl", "bf16", "bf16+cl"))
                     + f" | {fastest['frames_per_s']:.0f} ({fastest['variant']}) |")
    return lines


def sampling(r: dict) -> list[str]:
    t = {k: v["median_ms"] for k, v in r["paths"]["times"].items()}
    step = r["step"]
    a = r["args"]
    lines = ["Baseline: decoding the same windows from one PNG file per frame (`cv2.imread`), timed in turns with "
             f"the trainer's sampling; a [{a['batch']}, {a['window']}] batch of {a['size']}x{a['size']} windows from "
             f"{r['paths']['train_frames']:,} memory-mapped training frames, warm page cache on both sides.", "",
             "| what comes out | trainer's sampling, ms / batch | PNG decoding, ms / batch | speed-up |",
             "|---|---:|---:|---:|",
             f"| uint8 frames (`sample_windows` of the replay buffer) | {t['sample_u8']:.2f} | {t['png_u8']:.2f} | "
             f"{_x(t['png_u8'], t['sample_u8'])} |",
             f"| float frames in [-1, 1] and flow maps (+ `WindowToModelInputs`) | {t['trainer']:.2f} | "
             f"{t['png_float']:.2f} | {_x(t['png_float'], t['trainer'])} |", "",
             f"Against one training step in the same process ({step['variant']}, cpu preset, generator phase, "
             f"{step['median_ms']:.0f} ms): sampling + conversion is {100 * t['trainer'] / step['median_ms']:.2f}% "
             "of it."]
    if r.get("scaling"):
        lines += ["", f"As the dataset grows ({a['scale_size']}x{a['scale_size']} frames, each size in a fresh "
                  "process; the process's own memory, "
                  "RssAnon, from before the buffer is made to after the samples; the memory map's pages are page "
                  "cache):", "", "| frames (train) | ms / sample + conversion | RssAnon growth MiB |",
                  "|---:|---:|---:|"]
        lines += [f"| {s['frames']:,} ({s['train_frames']:,}) | {s['median_ms']:.2f} | "
                  f"{s['growth_kib']['RssAnon'] / 1024:.1f} |" for s in r["scaling"]]
    return lines


def planning(r: dict) -> list[str]:
    mpc, rows = r["mpc"], r["rows"]
    baseline = r["baseline"]
    base = rows[baseline]["median_ms"]
    compiled = ("; \"compiled step\": the generator's step through torch.compile, inductor, frozen weights "
                "(`mpc.compile=true`)"
                if any("compiled" in name for name in rows) else "")
    nchw = ("; \"NCHW weights\": the model's weights NCHW (the control recipe's `channels_last=false`), every other "
            "variant's channels_last" if any("NCHW" in name for name in rows) else "")
    actor = (" and the actor run at every imagined step though no plan reads it (\"actor run\"; the other variants "
             "without the actor prior plan with the generator alone)" if "actor run" in baseline else "")
    lines = [f"Baseline: \"{baseline}\": fp32 imagination (`precision=fp32`, configs/control.yaml's default) "
             f"with every candidate's first imagined step encoded apart (before the candidates shared it){actor}, "
             f"interleaved with the other variants over the same observations. One decision of the control recipe's "
             f"MPC ({r['planner']}, K={mpc['context']}, horizon {mpc['horizon']}, {mpc['candidates']} candidates, "
             f"{mpc['optim_steps']} optimisation steps; \"carried warm-up\": the last decision's state stepped once "
             f"instead of K-1 warm-up frames; \"half\": with the actor prior and half the optimisation "
             f"steps{compiled}{nchw}), the cpu preset's ACVG at 64x64, {r['machine'].get('threads', 1)} thread(s).", "",
             "| variant | ms / decision (median) | p10-p90 | speed-up |", "|---|---:|---:|---:|"]
    for name, row in rows.items():
        lines.append(f"| {name} | {row['median_ms']:.1f} | {row['p10_ms']:.1f}-{row['p90_ms']:.1f} | "
                     f"{_x(base, row['median_ms'])} |")
    if "profile" in r:  # --profile: where the time of a decision goes
        shares = ", ".join(f"`{op}` {100 * share:.0f}%" for op, share in r["profile"]["shares"].items())
        lines += ["", f"Where a decision's time goes (\"{r['profile']['variant']}\", torch.profiler, the share of "
                      f"the operators' own CPU time): {shares}."]
    return lines


def official(r: dict) -> list[str]:
    groups: dict[tuple, dict] = {}
    for row in r["rows"]:
        groups.setdefault((row["size"], row["phase"]), {})[row["variant"]] = row
    lines = ["Baseline: the official TF2 code's own training step (../shared/official-baseline), each side in "
             "fresh processes one after the other, at the official widths (32/64/128, ConvLSTM 128), batch 8, "
             "K=5, T=10, the same thread count. Speed-up = official seconds / ours, the median over rounds "
             "(per-round range in brackets).", "",
             "| size | phase | rounds | official s / step | ours fp32 NCHW | ours fp32 channels_last | "
             "ours bf16 + channels_last | peak RSS, bf16+cl / official |", "|---:|---|---:|---:|---:|---:|---:|---:|"]

    def cell(row: dict | None) -> str:
        if row is None:
            return "—"
        low, high = row.get("speedup_range") or (None, None)
        return f"{row['speedup']:.2f}x" + (f" [{low:.2f}, {high:.2f}]" if row.get("rounds", 1) > 1 else "")
    for (size, phase), v in groups.items():
        any_row = next(iter(v.values()))
        rss = f"{v['bf16+cl']['rss_ratio']:.2f}" if "bf16+cl" in v else "—"
        lines.append(f"| {size} | {phase} | {any_row.get('rounds', 1)} | {any_row['official_s']:.3f} | "
                     + " | ".join(cell(v.get(name)) for name in ("fp32", "fp32+cl", "bf16+cl")) + f" | {rss} |")
    tf = sorted({row.get("tf") for row in r["rows"]} - {None})
    dates = sorted({row["date"] for row in r["rows"] if "date" in row})
    notes = ([f"TensorFlow {', '.join(tf)} for the official side."] if tf else []) \
        + ([f"Rows measured on {', '.join(dates)}."] if len(dates) > 1 else [])
    if notes:
        lines += ["", " ".join(notes)]
    return lines


#: the page's sections in order: (JSON stem, heading, script, renderer, what to run when the JSON is absent)
SECTIONS: tuple[tuple[str, str, str, Callable[[dict], list[str]], str], ...] = (
    ("training_step", "Training step", "bench_training_step.py", training_step,
     "`python benchmarks/bench_training_step.py --sizes 64 128 --write`"),
    ("training_step_cuda", "Training step on CUDA", "bench_training_step.py", training_step,
     "`python benchmarks/run_all.py --device cuda` on a machine with a GPU"),
    ("imagination", "Imagination", "bench_imagination.py", imagination,
     "`python benchmarks/bench_imagination.py --write`"),
    ("imagination_cuda", "Imagination on CUDA", "bench_imagination.py", imagination,
     "`python benchmarks/run_all.py --device cuda` on a machine with a GPU"),
    ("sampling", "Sampling", "bench_sampling.py", sampling, "`python benchmarks/bench_sampling.py --write`"),
    ("planning", "Planning", "bench_planning.py", planning, "`python benchmarks/bench_planning.py --write`"),
    ("official", "Against the official code", "bench_official.py", official,
     "`python benchmarks/bench_official.py --sizes 64 128 --rounds 3 --write` after preparing the official code "
     "(../shared/official-baseline/README.md)"),
)


def json_path(results_dir: Path, stem: str) -> Path:
    return Path(results_dir) / f"results_{stem}.json"


def section(stem: str, result: dict | None) -> str:
    """The markdown section of one benchmark's result (None: the line that says it has not been run here)."""
    _, heading, script, render, run = next(s for s in SECTIONS if s[0] == stem)
    lines = [f"## {heading} ({script})", ""]
    if result is None:
        return "\n".join(lines + [f"No result here: results_{stem}.json is absent. Run {run}.", ""])
    commands = result.get("commands") or [result["command"]]
    lines += [f"Machine: {describe(result['machine'])}.",
              "Command: " + "; ".join(f"`{c}`" for c in commands)
              + (" (--quick: few repeats, not for comparison)" if result.get("quick") else "") + ".", ""]
    return "\n".join(lines + render(result) + [""])


def page(results_dir: Path) -> str:
    """The whole of results.md for the JSON files in `results_dir`."""
    parts = [TITLE, "",
             "Generated by `python benchmarks/results_page.py` from the results_*.json beside it (each benchmark's "
             "`--write` and `python benchmarks/run_all.py` regenerate it). Every ratio is between runs in the same "
             "process or the same sitting on the machine named; absolute times are that machine's, so measure yours. "
             "How these numbers came about and the speed levers tried: docs/experiments.md, \"Speed levers measured\".",
             ""]
    for stem, *_ in SECTIONS:
        path = json_path(results_dir, stem)
        parts.append(section(stem, json.loads(path.read_text()) if path.exists() else None))
    return "\n".join(parts)


def write_page(results_dir: Path) -> Path:
    """Write results.md into `results_dir` from its JSON files; returns its path."""
    out = Path(results_dir) / "results.md"
    out.write_text(page(results_dir))
    return out


def save(results_dir: Path, stem: str, result: dict) -> Path:
    """Write results_<stem>.json and regenerate results.md in `results_dir`; returns the page's path."""
    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    json_path(results_dir, stem).write_text(json.dumps(result, indent=1) + "\n")
    return write_page(results_dir)


def report(stem: str, result: dict, results_dir: Path | None) -> None:
    """What a benchmark does with its result: print its section and, with a results_dir (`--write`), save it
    there (results_<stem>.json and the regenerated results.md)."""
    print(section(stem, result))
    if results_dir is not None:
        print(f"wrote {save(results_dir, stem, result)} and results_{stem}.json")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results-dir", type=Path, default=HERE, help="the folder of the results_*.json (and results.md)")
    args = p.parse_args(argv)
    print(f"wrote {write_page(args.results_dir)}")


if __name__ == "__main__":
    main()

"""One markdown row per trained run from its eval.json: the scores the levers against the blur are judged by.

    python docs/experiments/lever_table.py RUN_DIR [RUN_DIR ...]

Columns: the closed loop's PSNR and SSIM, the gradient ratio (imagined over true RMS image gradient; 1 = as
sharp as the truth) over the 20 frames and at t=1, 5, 10, 20, Mathieu's sharpness difference (dB), the PSNR
with a_(K-1) held and with the true future actions (the oracle gap is their difference), and the closed
loop under the N(0, 0.2) noise ablation; copy-last's PSNR from the same evaluation.
"""

import json
import sys
from pathlib import Path

HEADER = ("| run | PSNR | SSIM | grad. ratio mean / t=1 / 5 / 10 / 20 | sharpness diff. (dB) | held | true actions "
          "| under noise | copy-last |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|")


def row(run: str) -> str:
    e = json.loads((Path(run) / "eval.json").read_text())
    name = e["model"]
    r = e["results"][name]
    g = r["gradient_ratio_per_step"]
    ratio = f"{r['gradient_ratio']:.2f} / " + " / ".join(f"{g[t - 1]:.2f}" for t in (1, 5, 10, 20) if t <= len(g))
    conditions = e.get("action_effect", {}).get(name, {}).get("conditions", {})
    held, true = (conditions.get(c, {}).get("psnr") for c in ("held", "oracle"))
    noise = e.get("ablations", {}).get("noise", {}).get("results", {}).get(name, {}).get("psnr")
    fmt = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
    return (f"| `{run}` | {r['psnr']:.2f} | {r['ssim']:.3f} | {ratio} | {r['sharpness_difference']:.2f} | "
            f"{fmt(held)} | {fmt(true)} | {fmt(noise)} | {e['results']['copy_last']['psnr']:.2f} |")


if __name__ == "__main__":
    print(HEADER)
    for run in sys.argv[1:]:
        print(row(run))

"""Run the training recipe with every gradient norm logged: how spiky is each network's gradient?

    python docs/experiments/gradient_norms.py OUT.txt [train_acvg.py overrides ...]

Runs `recipes/train_acvg.py` with its overrides and writes, for every optimizer step that clips
(`optim.grad_clip` set, as in the cpu preset), one line "TENSORS NORM" to OUT.txt: the number of parameter
tensors of the network it clips (which tells the generator, the actor and the discriminator apart: 24 for
the cpu preset's actor) and its total gradient norm before clipping. At the end it prints, per network,
the median, the 99th percentile and the largest norm. Adam's
step after one very large (clipped) gradient is many times the learning rate, so a run whose largest norm
is thousands of times its median takes steps far from where it was (docs/experiments.md, "Ninth round").
"""

import runpy
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]


def main(out: str, overrides: list[str]) -> None:
    log = open(out, "w")
    clip = torch.nn.utils.clip_grad_norm_

    def logged(params, max_norm, *args, **kwargs):
        params = list(params)
        norm = clip(params, max_norm, *args, **kwargs)
        log.write(f"{len(params)} {float(norm):.6g}\n")
        return norm

    torch.nn.utils.clip_grad_norm_ = logged  # the trainer calls it through torch.nn.utils
    sys.argv = [str(ROOT / "recipes/train_acvg.py"), *overrides]
    try:
        runpy.run_path(sys.argv[0], run_name="__main__")
    finally:
        log.close()
    summarise(out)


def summarise(out: str) -> None:
    rows = np.loadtxt(out, ndmin=2)
    for count in np.unique(rows[:, 0]):
        norms = rows[rows[:, 0] == count, 1]
        print(f"{int(count)} parameter tensors: {len(norms)} steps, median {np.median(norms):.3g}, "
              f"99th percentile {np.percentile(norms, 99):.3g}, largest {norms.max():.3g}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    main(sys.argv[1], sys.argv[2:])

"""Two controllers compared episode by episode on the same seeded episodes (the same floor plans, starts and
walkers): the paired difference of their success and collision rates, with a 95% interval."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from acvg_rl.evaluation.intervals import mean_ci


def read_episodes(path: str | Path) -> dict[str, dict[int, dict[str, Any]]]:
    """episodes.csv of `recipes/control.py` -> {controller: {seed: row}} (success / collided as bools). A file
    with no controller column (recipes/train_policy.py's, recipes/train_model_free.py's: one agent) is labelled
    by its folder's name."""
    out: dict[str, dict[int, dict[str, Any]]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            row.setdefault("controller", Path(path).resolve().parent.name)
            row = {**row, "success": row["success"] == "True", "collided": row["collided"] == "True",
                   "steps": int(row["steps"])}
            out.setdefault(row["controller"], {})[int(row["seed"])] = row
    return out


def paired_difference(a: dict[int, dict[str, Any]], b: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """A - B over the seeds both ran: success and collision rate differences with 95% t intervals, and how many
    episodes only A (only B) succeeded in."""
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise ValueError("the two controllers share no episode seed")
    out: dict[str, Any] = {"episodes": len(seeds)}
    for key in ("success", "collided"):
        d = np.array([float(a[s][key]) - float(b[s][key]) for s in seeds])
        mean, lo, hi = mean_ci(d) if len(d) > 1 else (d.mean(), d.mean(), d.mean())
        out[key] = {"difference": float(mean), "ci95": [float(lo), float(hi)]}
    out["only_a_succeeded"] = sum(a[s]["success"] and not b[s]["success"] for s in seeds)
    out["only_b_succeeded"] = sum(b[s]["success"] and not a[s]["success"] for s in seeds)
    return out


def main(argv: list[str] | None = None) -> None:
    """python -m acvg_rl.control.paired EPISODES_CSV [...] --pair "LABEL A" "LABEL B" [--pair ...]: a markdown
    table of A - B, paired by episode seed, over the controllers of the given episodes.csv files (a label's
    episodes from several files are pooled; one seed twice is refused)."""
    import argparse

    p = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    p.add_argument("episodes", nargs="+", type=Path)
    p.add_argument("--pair", nargs=2, action="append", required=True, metavar=("A", "B"))
    args = p.parse_args(argv)
    rows: dict[str, dict[int, dict[str, Any]]] = {}
    for path in args.episodes:  # one controller's episodes may come from several runs (other seeds)
        for label, by_seed in read_episodes(path).items():
            repeated = sorted(set(rows.get(label, {})) & set(by_seed))
            if repeated:  # two runs of one label on one seed: pairing by name would silently drop one
                raise SystemExit(f"error: controller {label!r} ran seed {repeated[0]} in {path} and in an earlier "
                                 f"file; relabel one file's rows to compare them")
            rows.setdefault(label, {}).update(by_seed)
    print("| A | B | episodes | success A - B [95%] | only A / only B succeeded | collisions A - B [95%] |")
    print("|---|---|---:|---|---:|---|")
    for a, b in args.pair:
        missing = [x for x in (a, b) if x not in rows]
        if missing:
            raise SystemExit(f"error: no controller {missing[0]!r} in {', '.join(map(str, args.episodes))}; "
                             f"there are {sorted(rows)}")
        d = paired_difference(rows[a], rows[b])
        s, c = d["success"], d["collided"]
        print(f"| {a} | {b} | {d['episodes']} | {s['difference']:+.2f} [{s['ci95'][0]:+.2f}, {s['ci95'][1]:+.2f}] | "
              f"{d['only_a_succeeded']} / {d['only_b_succeeded']} | {c['difference']:+.2f} "
              f"[{c['ci95'][0]:+.2f}, {c['ci95'][1]:+.2f}] |")


if __name__ == "__main__":
    main()

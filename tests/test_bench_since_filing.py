"""benchmarks/bench_since_filing.py: the filing's code is the one timed, on the model it says, and the ratios."""

from __future__ import annotations

import subprocess
import sys
from argparse import Namespace
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
import bench_since_filing as bench  # noqa: E402


def _has_commit(ref: str) -> bool:
    return subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", f"{ref}^{{commit}}"],
                          capture_output=True).returncode == 0


def test_a_commit_missing_from_the_history_is_a_one_line_error(tmp_path):
    with pytest.raises(SystemExit, match="cannot read commit 0000000 .*git fetch --unshallow"):
        bench.extract("0000000", tmp_path)


def _row(horizon, params, gen, actor, dual, iterations):
    return {"horizon": horizon, "widths": [8, 16, 32], "precision": "float32", "channels_last": False,
            "params": params, "iterations": iterations, "phases": {"generator": gen, "actor": actor, "dual": dual}}


def test_the_report_takes_each_ratio_within_a_round_and_the_job_from_the_phase_lengths():
    its_then, its_now = {"generator": 300, "actor": 100, "dual": 150}, {"generator": 450, "actor": 450, "dual": 225}
    rounds = [{"filing": _row(10, 1000, 0.6, 0.3, 0.6, its_then), "filing-auto": _row(10, 1000, 0.5, 0.3, 0.5, its_then),
               "same-model": _row(10, 1000, 0.3, 0.1, 0.3, its_now), "today": _row(20, 2000, 0.6, 0.2, 0.6, its_now)},
              {"filing": _row(10, 1000, 0.9, 0.3, 0.6, its_then), "filing-auto": _row(10, 1000, 0.5, 0.3, 0.5, its_then),
               "same-model": _row(10, 1000, 0.3, 0.1, 0.3, its_now), "today": _row(20, 2000, 0.6, 0.2, 0.6, its_now)}]
    text = bench.report(rounds, Namespace(ref="abc1234", repeats=5), "a machine")
    # generator, same model: 0.6 / 0.3 = 2x and 0.9 / 0.3 = 3x in the two rounds -> median 2.5x, range 2-3x;
    # its median step 0.3 s over 8 x 10 predicted frames = 3.75 ms a frame
    assert "| same-model | today | 8/16/32 (1k params) | 10 | float32 | generator | 0.300 | 2.50x | 2.00-3.00x | 3.75 |" in text
    # the filing's job: 300 x 0.6 + 100 x 0.3 + 150 x 0.6 = 300 s (round 1) and 390 s (round 2); 550 x 8 x 10
    # frames -> 146.7 and 112.8 frames / s. Today's: 450 x 0.6 + 450 x 0.2 + 225 x 0.6 = 495 s, 1125 x 8 x 20
    # frames -> 363.6 frames / s, 2.48x and 3.22x the filing's
    assert "| filing | 300 / 100 / 150 | 10 | 345 | 129.7 | 1.00x | 1.00-1.00x |" in text
    assert "| today | 450 / 450 / 225 | 20 | 495 | 363.6 | 2.85x | 2.48-3.22x |" in text


@pytest.mark.skipif(not _has_commit(bench.FILING_REF), reason=f"the clone lacks commit {bench.FILING_REF}")
def test_the_filing_child_runs_the_filing_code_and_same_model_builds_the_filing_model(tmp_path):
    tree = bench.extract(bench.FILING_REF, tmp_path)
    args = Namespace(threads=1, repeats=1)
    filing = bench.run_child(tree, "filing", {}, args)
    same = bench.run_child(REPO, "same-model", bench.filing_model_settings(tree), args)
    assert Path(filing["tree"]) == tree.resolve() and Path(same["tree"]) == REPO.resolve()
    assert filing["precision"] == "float32" and not filing["channels_last"]
    # the very model the filing's preset built (its widths, its parameter count), at its horizon
    assert (same["params"], same["widths"], same["horizon"]) == (filing["params"], filing["widths"], filing["horizon"])
    assert filing["horizon"] == 10 and filing["widths"] == [8, 16, 32]
    assert all(t > 0 for t in (*filing["phases"].values(), *same["phases"].values()))

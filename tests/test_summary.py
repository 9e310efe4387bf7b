"""The printed summary of an evaluation: the actor's share is undefined when the oracle gap may be 0."""

import math

from acvg_rl.reporting.summary import format_results
from acvg_rl.reporting.tables import action_effect_table


def _report(gap_ci, share=0.25, share_ci=(0.1, 0.4)):
    return {"split": "test", "context": 5, "horizon": 20, "num_windows": 8, "metrics": {}, "results": {},
            "action_effect": {"acvg": {"conditions": {}, "metrics": {"psnr": {
                "gap": 0.01 if gap_ci[0] <= 0 else 1.8, "gap_ci95": list(gap_ci), "share": share,
                "share_ci95": list(share_ci)}}}}}


def test_share_of_a_gap_that_may_be_zero_is_undefined():
    line = next(x for x in format_results(_report([-0.06, 0.06], math.nan, (math.nan, math.nan)))
                if "action effect" in x)
    assert "undefined" in line and "%" not in line
    line = next(x for x in format_results(_report([-0.06, 0.06], None, (None, None))) if "action effect" in x)
    assert "undefined" in line  # as read back from eval.json (NaN is written as null)
    line = next(x for x in format_results(_report([1.5, 2.1])) if "action effect" in x)
    assert "its actor wins 25% [10, 40]" in line and "undefined" not in line


def test_the_results_table_says_undefined_instead_of_a_number():
    rows = action_effect_table(_report([-0.06, 0.06], None, (None, None)))
    assert any("undefined" in r for r in rows)
    assert any("25.0% [10.0, 40.0]" in r for r in action_effect_table(_report([1.5, 2.1])))

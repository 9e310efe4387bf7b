"""The printed summary of an evaluation: the actor's share is flagged when the oracle gap may be 0."""

from acvg_rl.reporting.summary import format_results


def _report(gap_ci):
    return {"split": "test", "context": 5, "horizon": 20, "num_windows": 8, "metrics": {}, "results": {},
            "action_effect": {"acvg": {"metrics": {"psnr": {"gap": 0.01, "gap_ci95": gap_ci, "share": 9.06,
                                                             "share_ci95": [-4.24, 9.06]}}}}}


def test_share_of_a_gap_that_may_be_zero_is_flagged():
    line = next(x for x in format_results(_report([-0.06, 0.06])) if "action effect" in x)
    assert "its actor wins 906%" in line and "means nothing" in line
    line = next(x for x in format_results(_report([1.5, 2.1])) if "action effect" in x)
    assert "its actor wins 906%" in line and "means nothing" not in line

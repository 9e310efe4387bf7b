"""The evaluation study: noise only on the models' inputs, the action-effect arithmetic, the doubled
interval on the same dataset, and the report's shape (random backbones: plumbing only)."""

import math

import numpy as np
import pytest
import torch

from acvg_rl.evaluation.evaluate import Collected, Condition, collect
from acvg_rl.evaluation.metric_suite import build_metrics
from acvg_rl.evaluation.study import EvalOptions, run_study
from acvg_rl.evaluation.summarise import action_effect
from acvg_rl.data.dataset import iter_windows
from acvg_rl.world_model import build_world_model
from acvg_rl.world_model.model import ACVGWorldModel
from synthetic import build_panning_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return build_panning_dataset(tmp_path_factory.mktemp("data") / "panning")


class Spy(ACVGWorldModel):
    """A world model that records the context actions and future actions it receives."""

    def __init__(self, model: ACVGWorldModel) -> None:
        super().__init__(model.generator, model.actor)
        self.seen = []

    def rollout(self, context, horizon, action_mode="closed_loop", future_actions=None):
        self.seen.append((action_mode, context["action"].clone(),
                          None if future_actions is None else future_actions.clone()))
        return super().rollout(context, horizon, action_mode, future_actions)


def test_noise_reaches_only_the_model_inputs(dataset):
    torch.manual_seed(0)
    model = Spy(build_world_model("acvg", 32, 2, widths=(4, 4, 8), convlstm_channels=8))
    conditions = {"acvg": Condition("acvg", "closed_loop"), "acvg@oracle": Condition("acvg", "given")}
    suite = build_metrics(["psnr", "action_error"])
    clean = collect({"acvg": model}, conditions, iter_windows(dataset, "test", window=9, batch_size=4), 3, suite)
    clean_seen = list(model.seen)
    model.seen.clear()
    noisy = collect({"acvg": model}, conditions, iter_windows(dataset, "test", window=9, batch_size=4), 3, suite,
                    action_noise=0.2, noise_seed=1)
    window = next(iter_windows(dataset, "test", window=9, batch_size=4))
    (_, ctx_c, _), (_, _, fut_c) = clean_seen[:2]
    (_, ctx_n, _), (mode, ctx_n2, fut_n) = model.seen[:2]
    assert torch.equal(ctx_c, window["action"][:, :3]) and torch.equal(fut_c, window["action"][:, 3:])
    assert (ctx_n - ctx_c).std().item() == pytest.approx(0.2, rel=0.5) and torch.equal(ctx_n, ctx_n2)  # one draw
    assert mode == "given" and not torch.equal(fut_n, fut_c)
    # what the errors are measured against stays clean: the held-action reference is unchanged
    np.testing.assert_array_equal(noisy.held_action_se, clean.held_action_se)
    again = collect({"acvg": model}, conditions, iter_windows(dataset, "test", window=9, batch_size=4), 3, suite,
                    action_noise=0.2, noise_seed=1)
    np.testing.assert_array_equal(again.frame["acvg"]["psnr"], noisy.frame["acvg"]["psnr"])  # seeded


def test_action_effect_gap_and_share_by_hand():
    col = Collected()
    held = np.array([[10.0, 10.0], [12.0, 12.0], [11.0, 11.0]])
    col.frame = {"h": {"psnr": held}, "o": {"psnr": held + np.array([2.0, 4.0])},
                 "c": {"psnr": held + np.array([1.0, 1.0])}}
    r = action_effect(col, "c", "h", "o")["psnr"]
    assert r["gap_per_step"] == [2.0, 4.0] and r["gap"] == 3.0 and r["gap_ci95"] == [3.0, 3.0]
    assert r["share_per_step"] == [0.5, 0.25] and r["share"] == pytest.approx(2 / 6)
    assert r["share_ci95"] == pytest.approx([1 / 3, 1 / 3])
    assert "share" not in action_effect(col, None, "h", "o")["psnr"]  # no actor: only the gap


def test_share_is_undefined_where_the_gap_interval_reaches_zero():
    col = Collected()
    held = np.array([[10.0, 10.0], [12.0, 12.0], [11.0, 11.0]])
    # step 0: a clear gap of 2; step 1: gaps +0.5, -0.2, 0.1 (interval over 0); over the horizon still over 0
    col.frame = {"h": {"psnr": held}, "o": {"psnr": held + np.array([[2.0, 0.5], [2.0, -0.2], [2.0, 0.1]])},
                 "c": {"psnr": held + 0.5}}
    r = action_effect(col, "c", "h", "o")["psnr"]
    assert r["share_per_step"][0] == pytest.approx(0.25) and math.isnan(r["share_per_step"][1])
    assert r["gap_ci95"][0] > 0 and "share_undefined" not in r and math.isfinite(r["share"])
    col.frame["o"]["psnr"] = held + np.array([[1.0, 1.0], [-1.0, -1.0], [0.1, 0.1]])
    r = action_effect(col, "c", "h", "o")["psnr"]
    assert math.isnan(r["share"]) and all(math.isnan(x) for x in r["share_ci95"]) and "reaches 0" in r["share_undefined"]


def test_study_report_has_the_action_effect_and_both_ablations(dataset):
    torch.manual_seed(0)
    kw = dict(widths=(4, 4, 8), convlstm_channels=8)
    models = {"acvg": build_world_model("acvg", 32, 2, **kw), "acvg_fa": build_world_model("acvg_fa", 32, 2, **kw),
              "mcnet": build_world_model("mcnet", 32, 2, **kw), "copy_last": build_world_model("copy_last", 32, 2)}
    options = EvalOptions(context=3, horizon=10, batch_size=4, interval_horizon=4, noise_seeds=(0, 1),
                          keep_examples=2, progress=False, random_backbones=True)
    report, examples = run_study(models, dataset, options)
    assert list(report["results"]) == list(models)
    acvg = report["results"]["acvg"]
    for key in ("psnr", "ssim", "lpips", "vgg_cosine", "fvd", "action_mse", "held_action_mse"):
        assert key in acvg, key
    assert len(acvg["lpips_per_step"]) == 10 and len(acvg["psnr_ci95_per_step"]) == 10
    assert report["metrics"]["fvd"]["computed"] and "random backbone" in report["metrics"]["fvd"]["note"]
    assert report["results"]["mcnet"]["action_mode"] == "fixed" and "action_mse" not in report["results"]["mcnet"]
    effect = report["action_effect"]
    assert set(effect) == {"acvg", "acvg_fa"}  # the action-conditioned models
    assert set(effect["acvg"]["conditions"]) == {"actor", "held", "oracle"} and "share" in effect["acvg"]["metrics"]["psnr"]
    assert set(effect["acvg_fa"]["conditions"]) == {"held", "oracle"} and "share" not in effect["acvg_fa"]["metrics"]["psnr"]
    # acvg_fa runs held by itself: its own condition and its "held" one are the same numbers
    assert effect["acvg_fa"]["conditions"]["held"]["psnr"] == report["results"]["acvg_fa"]["psnr"]
    interval = report["ablations"]["interval"]
    assert interval["stride"] == 2 and interval["horizon"] == 4 and len(interval["results"]["acvg"]["psnr_per_step"]) == 4
    assert not interval["metrics"]["fvd"]["computed"]  # 4 frames: too short for I3D, said so
    noise = report["ablations"]["noise"]
    assert set(noise["results"]) == {"acvg", "acvg_fa"} and noise["results"]["acvg"]["num_seeds"] == 2
    assert "fvd_ci95" in noise["results"]["acvg"] and noise["skipped"] == ["mcnet", "copy_last"]
    assert len(examples) == 2 and {"truth", "acvg", "acvg@oracle", "acvg_action"} <= set(examples[0])

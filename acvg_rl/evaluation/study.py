"""The whole evaluation both recipes run: the models on held-out windows, the action-effect measure, and
the paper's two ablations (doubled test interval; N(0, sigma) noise on the action inputs over seeds)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from acvg_rl.data.dataset import iter_windows, window_starts
from acvg_rl.evaluation.evaluate import Collected, Condition, collect, own_mode
from acvg_rl.evaluation.metric_suite import METRIC_NAMES, MetricSuite, build_metrics, fvd_too_short
from acvg_rl.evaluation.summarise import action_effect, summarise_condition, summarise_over_seeds
from acvg_rl.world_model.model import ACVGWorldModel

HELD, ORACLE = "held", "oracle"


@dataclass
class EvalOptions:
    """What to evaluate (configs/evaluate.yaml and the train recipe's `eval:` section map onto this)."""

    split: str = "test"
    context: int = 5
    horizon: int = 20
    batch_size: int = 16
    max_windows: int | None = None
    stride: int = 1                      # test sampling interval, in dataset frames
    metrics: tuple[str, ...] = METRIC_NAMES
    weights_dir: str | None = None
    action_effect: bool = True
    interval_stride: int = 2             # the doubled-interval ablation; 0 turns it off
    interval_horizon: int = 15
    noise_sigma: float = 0.2             # the noisy-action ablation; 0 turns it off
    noise_seeds: tuple[int, ...] = (0, 1, 2)
    keep_examples: int = 4
    progress: bool = True
    random_backbones: bool = False       # tests only

    @classmethod
    def from_config(cls, cfg: Any, context: int, horizon: int, keep_examples: int = 4) -> "EvalOptions":
        """From an `eval:` config section (configs/train.yaml, configs/evaluate.yaml)."""
        return cls(split=str(cfg.split), context=int(context), horizon=int(horizon), batch_size=int(cfg.batch_size),
                   max_windows=None if cfg.max_windows is None else int(cfg.max_windows), stride=int(cfg.stride),
                   metrics=tuple(cfg.metrics), weights_dir=None if cfg.weights_dir is None else str(cfg.weights_dir),
                   action_effect=bool(cfg.action_effect), interval_stride=int(cfg.interval.factor or 0),
                   interval_horizon=int(cfg.interval.horizon), noise_sigma=float(cfg.noise.sigma or 0.0),
                   noise_seeds=tuple(int(s) for s in cfg.noise.seeds), keep_examples=int(keep_examples),
                   progress=bool(cfg.get("progress", True)))


def condition_name(model: str, variant: str | None = None) -> str:
    return model if variant is None else f"{model}@{variant}"


def _windows(dataset: Path, options: EvalOptions, horizon: int, stride: int):
    window = options.context + horizon
    n = len(window_starts(dataset, options.split, window=window, stride=stride, max_windows=options.max_windows))
    it = iter_windows(dataset, options.split, window=window, batch_size=options.batch_size,
                      max_windows=options.max_windows, stride=stride)
    return it, math.ceil(n / options.batch_size)


def run_study(models: dict[str, ACVGWorldModel], dataset: str | Path, options: EvalOptions = EvalOptions(),
              device: torch.device = torch.device("cpu"),
              suite: MetricSuite | None = None) -> tuple[dict[str, Any], list[dict[str, torch.Tensor]]]:
    """Evaluate `models` (label -> world model) on the same windows of `dataset`.

    Returns the report (what eval.json holds) and example clips (truth and every condition's prediction).
    A stochastic generator's latents are drawn from torch's generator seeded with 0 here (the caller's RNG state
    is restored after), so a re-run scores the same samples."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        return _run_study(models, dataset, options, device, suite)


def _run_study(models, dataset, options, device, suite):
    dataset = Path(dataset)
    suite = suite or build_metrics(options.metrics, options.weights_dir, device, options.random_backbones)
    conditions = {condition_name(n): Condition(n, own_mode(m)) for n, m in models.items()}
    effect_of: dict[str, tuple[str | None, str, str]] = {}  # model -> (closed, held, oracle) condition names
    if options.action_effect:
        for n, m in models.items():
            if not m.action_conditioned:
                continue
            held = condition_name(n) if own_mode(m) == "fixed" else condition_name(n, HELD)
            conditions[held] = Condition(n, "fixed")
            conditions[condition_name(n, ORACLE)] = Condition(n, "given")
            effect_of[n] = (condition_name(n) if m.has_actor else None, held, condition_name(n, ORACLE))

    windows, total = _windows(dataset, options, options.horizon, options.stride)
    main = collect(models, conditions, windows, options.context, suite, device, keep_examples=options.keep_examples,
                   progress=options.progress, desc="evaluating", total=total)
    report: dict[str, Any] = {
        "dataset": str(dataset), "split": options.split, "context": options.context, "horizon": options.horizon,
        "stride": options.stride, "num_windows": main.num_windows, "metrics": suite.status(options.horizon),
        "results": {n: summarise_condition(main, condition_name(n), conditions[condition_name(n)].mode)
                    for n in models},
        "action_effect": {}, "ablations": {},
    }
    for n, (closed, held, oracle) in effect_of.items():
        report["action_effect"][n] = {
            "has_actor": closed is not None,
            "conditions": {variant: summarise_condition(main, c, conditions[c].mode)
                           for variant, c in (("actor", closed), (HELD, held), (ORACLE, oracle)) if c is not None},
            "metrics": action_effect(main, closed, held, oracle),
        }
    if options.interval_stride and options.interval_stride > 0:
        report["ablations"]["interval"] = _interval_ablation(models, dataset, options, suite, device)
    if options.noise_sigma > 0 and options.noise_seeds and any(m.action_conditioned for m in models.values()):
        report["ablations"]["noise"] = _noise_ablation(models, dataset, options, suite, device)
    return report, main.examples


def _own_conditions(models: dict[str, ACVGWorldModel], only_action_conditioned: bool = False) -> dict[str, Condition]:
    return {condition_name(n): Condition(n, own_mode(m)) for n, m in models.items()
            if m.action_conditioned or not only_action_conditioned}


def _interval_ablation(models, dataset, options: EvalOptions, suite: MetricSuite, device) -> dict[str, Any]:
    stride = options.stride * options.interval_stride
    conditions = _own_conditions(models)
    windows, total = _windows(dataset, options, options.interval_horizon, stride)
    col = collect(models, conditions, windows, options.context, suite, device, progress=options.progress,
                  desc=f"interval x{options.interval_stride}", total=total)
    return {"stride": stride, "interval_factor": options.interval_stride, "horizon": options.interval_horizon,
            "num_windows": col.num_windows, "metrics": suite.status(options.interval_horizon),
            "results": {c: summarise_condition(col, c, cond.mode) for c, cond in conditions.items()}}


def _noise_ablation(models, dataset, options: EvalOptions, suite: MetricSuite, device) -> dict[str, Any]:
    conditions = _own_conditions(models, only_action_conditioned=True)
    per_seed: dict[str, list[dict[str, Any]]] = {c: [] for c in conditions}
    for seed in options.noise_seeds:
        windows, total = _windows(dataset, options, options.horizon, options.stride)
        col: Collected = collect(models, conditions, windows, options.context, suite, device,
                                 action_noise=options.noise_sigma, noise_seed=int(seed), progress=options.progress,
                                 desc=f"noise seed {seed}", total=total)
        for c, cond in conditions.items():
            per_seed[c].append(summarise_condition(col, c, cond.mode))
    return {"sigma": options.noise_sigma, "seeds": list(options.noise_seeds),
            "note": "N(0, sigma) added to the action inputs the models receive; targets and the held-action "
                    "reference stay clean; intervals are over the noise seeds",
            "results": {c: summarise_over_seeds(s) for c, s in per_seed.items()},
            "skipped": [n for n, m in models.items() if not m.action_conditioned]}


def fvd_note(report: dict[str, Any]) -> str | None:
    """Why the main FVD is missing, if it is."""
    status = report["metrics"].get("fvd")
    if status and not status["computed"]:
        return status["note"] or fvd_too_short(report["horizon"])
    return None

"""The cpu preset's training step now against the code the performance issue was filed on.

Issue 10 asks for "a training step of the cpu preset at least 2x faster than today's, so that the default job
gets twice the steps in the same time". Its "today" is commit 0a04283 (2026-12-13, the last commit before the
issue; `--ref` picks another). This benchmark extracts that tree's `acvg_rl/` and `configs/` with
`git archive` into a temporary folder and times the trainer's own `Trainer.train_step` (rollout, losses with
the discriminator's, backward, Adam steps, MCNet's margin rule) of every phase, each variant in a fresh
process whose `import acvg_rl` is that tree's, the variants alternating over rounds:

- `filing`: the code of the filing, its own cpu preset (widths 8/16/32, ConvLSTM 32, the residual output, the
  official ReLUs, T=10), in fp32: what its `precision=auto` ran on the machine the issue was measured on (an
  AMD CPU without AMX; that code's auto took bf16 on AMX CPUs only);
- `filing-auto`: the same under its `precision=auto` on this machine (bf16 autocast where the CPU has AMX);
- `same-model`: today's code on the filing's model and horizon (its model kwargs and discriminator, T=10,
  its phases' objective: the paper's held-action rule, sums over T), with today's defaults
  `precision=auto channels_last=true`: what the code alone gained. Its actor phase is today's default, the
  action loss through the actor's own recurrence (`loss.actor_through_generator=false`; the filing's went back
  through the frozen generator), which is most of that phase's gain;
- `today`: today's code and today's cpu preset as `python recipes/train_acvg.py` runs it (widths 8/16/48, the
  warp output and action head, T=20, teacher forcing, bf16 autocast + channels_last where the CPU runs bf16
  fast): the default job's step. It predicts twice the frames of the filing's (T=20 against 10), so its
  row also gives the time per predicted frame.

Every child trains on one fixed random batch (the data path is bench_sampling.py's), median of `--repeats`
steps after two warm-up steps per phase; the table gives the median over rounds and each ratio's range over
the rounds (a ratio is taken within a round).

    python benchmarks/bench_since_filing.py [--rounds 3] [--repeats 5] [--threads 2] [--write]

Needs the git history (a shallow clone lacks the commit: `git fetch --unshallow`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SECTION = "## The cpu preset's step since the issue was filed (bench_since_filing.py)"
FILING_REF = "0a04283"  # the last commit before issue 10 (2026-12-13 06:11 UTC)
PHASE_NAMES = ("generator", "actor", "dual")
#: variant -> (which tree, precision, channels_last, whether the filing preset's model replaces the tree's own)
VARIANTS = {
    "filing": ("filing", "fp32", False, False),
    "filing-auto": ("filing", "auto", False, False),
    "same-model": ("today", "auto", True, True),
    "today": ("today", "auto", True, False),
}
BATCH, K = 8, 5


def extract(ref: str, into: Path) -> Path:
    """`acvg_rl/` and `configs/` of commit `ref` under `into`; a clear error without the history."""
    try:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", ref, "acvg_rl", "configs"],
                                 check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        detail = e.stderr.decode().strip() if isinstance(e, subprocess.CalledProcessError) else str(e)
        raise SystemExit(f"error: cannot read commit {ref} from the git history of {REPO} ({detail}); "
                         "a shallow clone needs `git fetch --unshallow`") from None
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def filing_model_settings(tree: Path) -> dict:
    """Config values ({dotted key: value}) that give today's config the filing preset's model, discriminator
    and horizon, and the filing's objective where today's preset changed it (the paper's held actions, sums
    over T, no clipping or schedule)."""
    from omegaconf import OmegaConf

    preset = OmegaConf.load(tree / "configs" / "preset" / "cpu.yaml")
    train = OmegaConf.load(tree / "configs" / "train.yaml")
    return {"model.kwargs": OmegaConf.to_container(preset.model.kwargs),
            "loss.discriminator": OmegaConf.to_container(preset.loss.discriminator),
            "horizon": int(train.horizon), "teacher_forcing": 0.0, "loss.reduction": "sum",
            "optim.grad_clip": None, "optim.schedule": "constant", "optim.warmup_steps": 0}


# ---------------------------------------------------------------------------------------------- child
def _filing_trainer_config(cfg, TrainerConfig, names, steps, device):
    """The filing recipe's own TrainerConfig from `cfg` (recipes/train_acvg.py at 0a04283), for trees from
    before `acvg_rl.training.setup.trainer_config`."""
    from acvg_rl.training.setup import resolve_autocast

    return TrainerConfig(
        phases=names, steps=steps, context=cfg.context, lr=cfg.optim.lr, betas=tuple(cfg.optim.betas),
        grad_clip=cfg.optim.grad_clip, discriminator_lr=cfg.loss.discriminator_lr, p_l1=cfg.loss.p_l1,
        p_gdl=cfg.loss.p_gdl, p_action=cfg.loss.p_action, flow_weight=cfg.loss.flow_weight,
        adversarial=cfg.loss.adversarial, adversarial_weight=cfg.loss.adversarial_weight, margin=cfg.loss.margin,
        checkpoint_every=cfg.checkpoint_every, keep_checkpoints=cfg.keep_checkpoints, log_every=cfg.log_every,
        autocast_dtype=resolve_autocast(cfg.precision, device))


def child(args) -> None:
    """Time every phase's `Trainer.train_step` with the tree on sys.path[0]; print one JSON line."""
    tree = Path(args.tree).resolve()
    sys.path.insert(0, str(tree))
    import logging

    import torch
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    import acvg_rl
    if not Path(acvg_rl.__file__).resolve().is_relative_to(tree):
        raise SystemExit(f"error: imported {acvg_rl.__file__}, not the tree {tree}")
    from acvg_rl.data.transforms import flow_maps
    from acvg_rl.models.registry import build_discriminator
    from acvg_rl.training import setup
    from acvg_rl.training.trainer import Trainer, TrainerConfig
    try:
        from acvg_rl.world_model import build_world_model
    except ImportError:
        from acvg_rl.models.registry import build_world_model

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(tree / "configs"), version_base="1.3"):
        cfg = compose("train", overrides=["preset=cpu"])
    for key, value in {**json.loads(args.settings), "precision": args.precision}.items():
        OmegaConf.update(cfg, key, value, merge=False)
    size = 64
    window = cfg.context + cfg.horizon
    torch.manual_seed(0)
    wm = build_world_model(cfg.model.name, size, 2, **OmegaConf.to_container(cfg.model.kwargs, resolve=True))
    # what the recipe sets from the training actions (statistics and the actor's linear prior): values
    # of the right shape, which cost the same as the fitted ones
    if getattr(wm.generator, "action_standardize", False):
        wm.generator.set_action_statistics(torch.zeros(2), torch.ones(2))
    if getattr(wm.actor, "standardize", False):
        wm.actor.set_action_statistics(torch.zeros(2), torch.ones(2))
    if getattr(wm.actor, "autoregression", 0):
        k = wm.actor.autoregression
        wm.actor.set_autoregression(torch.eye(2).repeat(1, k) / k, torch.zeros(2))
    disc = build_discriminator(size, num_frames=window, **OmegaConf.to_container(cfg.loss.discriminator, resolve=True))
    channels_last = bool(args.channels_last) and bool(OmegaConf.select(cfg, "channels_last", default=False))
    if channels_last:
        wm, disc = wm.to(memory_format=torch.channels_last), disc.to(memory_format=torch.channels_last)
    frame = torch.rand(BATCH, window, 3, size, size, generator=torch.Generator().manual_seed(1)) * 2 - 1
    batch = TensorDict(frame=frame, flow=flow_maps(frame), action=torch.rand(BATCH, window, 2) * 2 - 1,
                       batch_size=[BATCH, window])
    names = list(PHASE_NAMES)
    steps, cpu = {n: 10**6 for n in names}, torch.device("cpu")
    config = (setup.trainer_config(cfg, names, steps, cpu) if hasattr(setup, "trainer_config")
              else _filing_trainer_config(cfg, TrainerConfig, names, steps, cpu))
    # timing only: no checkpoints, logs, progress bars or health measures inside the timed steps
    quiet = {"checkpoint_every": 10**9, "log_every": 10**9, "progress": False, "health_every": 0}
    fields = {f.name for f in dataclasses.fields(TrainerConfig)}
    config = dataclasses.replace(config, **{k: v for k, v in quiet.items() if k in fields})
    autocast_dtype = config.autocast_dtype
    with tempfile.TemporaryDirectory() as ckpt:
        trainer = Trainer(wm, disc, lambda: batch, config, ckpt)
        out = {"tree": str(tree), "horizon": int(cfg.horizon), "widths": list(cfg.model.kwargs.widths),
               "precision": str(autocast_dtype).replace("torch.", "") if autocast_dtype else "float32",
               "channels_last": channels_last, "params": sum(p.numel() for p in wm.parameters()),
               "iterations": {n: OmegaConf.select(cfg, f"phases.{n}.iterations") for n in names}, "phases": {}}
        for i, name in enumerate(names):
            trainer.phase_index, trainer.step = i, 0
            objective, params = trainer._setup_phase()
            times = []
            for r in range(2 + args.repeats):
                tic = time.perf_counter()
                trainer.train_step(objective, params)
                if r >= 2:
                    times.append(time.perf_counter() - tic)
            out["phases"][name] = statistics.median(times)
    print("RESULT " + json.dumps(out))


# ---------------------------------------------------------------------------------------------- parent
def run_child(tree: Path, variant: str, settings: dict, args) -> dict:
    _, precision, channels_last, _ = VARIANTS[variant]
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--tree", str(tree), "--precision", precision,
           "--channels-last", str(int(channels_last)), "--settings", json.dumps(settings),
           "--threads", str(args.threads), "--repeats", str(args.repeats)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tempfile.gettempdir())
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise SystemExit(f"error: the {variant} child failed:\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ref", default=FILING_REF)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--write", action="store_true")
    parser.add_argument("--results-dir", type=Path, default=HERE, help="where --write puts results.md and the JSON")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--tree", help=argparse.SUPPRESS)
    parser.add_argument("--precision", default="auto", help=argparse.SUPPRESS)
    parser.add_argument("--channels-last", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--settings", default="{}", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args)

    sys.path.insert(0, str(HERE))
    from machine import machine_header

    with tempfile.TemporaryDirectory() as tmp:
        filing = extract(args.ref, Path(tmp))
        same_model = filing_model_settings(filing)
        trees = {"filing": filing, "today": REPO}
        rounds = []
        for r in range(args.rounds):
            row = {}
            for variant, (which, _, _, filing_model) in VARIANTS.items():
                row[variant] = run_child(trees[which], variant, same_model if filing_model else {}, args)
                print(f"round {r + 1}: {variant:12s} " + "  ".join(
                    f"{p} {t:.3f} s" for p, t in row[variant]["phases"].items()), flush=True)
            rounds.append(row)
    text = report(rounds, args, machine_header(args.threads))
    print(text)
    if args.write:
        from results_page import write_section
        args.results_dir.mkdir(parents=True, exist_ok=True)
        write_section(args.results_dir / "results.md", text)
        (args.results_dir / "results_since_filing.json").write_text(
            json.dumps({"ref": args.ref, "rounds": rounds}, indent=1))


def report(rounds: list[dict], args, header: str) -> str:
    """The results.md section: per variant and phase the median seconds over rounds; ratios to `filing`
    taken within each round (median and range)."""
    first = rounds[0]
    lines = [SECTION, "",
             f"{header}. Commit {args.ref} (the code the issue was filed on) against this tree; batch {BATCH}, "
             f"K={K}, 64x64; `Trainer.train_step` of each phase on a fixed batch, median of {args.repeats} steps "
             f"after 2 warm-up, {len(rounds)} rounds of the four variants in turn, each in a fresh process. "
             "Speed-up = the filing code's fp32 step / the variant's, within a round: the median over rounds "
             "and the range.", "",
             "| variant | code | model | T | precision | phase | s / step | speed-up vs filing | range | "
             "ms / predicted frame |",
             "|---|---|---|---:|---|---|---:|---:|---|---:|"]
    for variant, info in first.items():
        which = VARIANTS[variant][0]
        model = "/".join(str(w) for w in info["widths"]) + f" ({info['params'] / 1e3:.0f}k params)"
        prec = info["precision"] + ("+cl" if info["channels_last"] else "")
        for phase in PHASE_NAMES:
            secs = [r[variant]["phases"][phase] for r in rounds]
            ratios = [r["filing"]["phases"][phase] / r[variant]["phases"][phase] for r in rounds]
            med = statistics.median(secs)
            lines.append(f"| {variant} | {which} | {model} | {info['horizon']} | {prec} | {phase} | {med:.3f} | "
                         f"{statistics.median(ratios):.2f}x | {min(ratios):.2f}-{max(ratios):.2f}x | "
                         f"{1e3 * med / (BATCH * info['horizon']):.2f} |")
    lines += ["", "The default job's training steps, each preset's phase lengths (iterations) times the step times "
              "above (sampling, checkpoints and evaluation apart); predicted frames = iterations x batch x T:", "",
              "| variant | iterations (generator / actor / dual) | T | training-step seconds | predicted frames / s "
              "| vs filing | range |", "|---|---|---:|---:|---:|---:|---|"]
    def job(row: dict) -> tuple[float, float]:
        """(training-step seconds, predicted frames / s) of a variant's job, by its own preset's phase lengths."""
        its = row["iterations"]
        secs = sum(its[p] * row["phases"][p] for p in PHASE_NAMES)
        return secs, sum(its.values()) * BATCH * row["horizon"] / secs

    for variant in ("filing", "filing-auto", "today"):
        info = first[variant]
        its = info["iterations"]
        jobs = [job(r[variant]) for r in rounds]
        ratios = [job(r[variant])[1] / job(r["filing"])[1] for r in rounds]
        lines.append(f"| {variant} | {' / '.join(str(its[p]) for p in PHASE_NAMES)} | {info['horizon']} | "
                     f"{statistics.median(j[0] for j in jobs):.0f} | {statistics.median(j[1] for j in jobs):.1f} | "
                     f"{statistics.median(ratios):.2f}x | {min(ratios):.2f}-{max(ratios):.2f}x |")
    lines += ["", f"Reproduce: `python benchmarks/bench_since_filing.py --rounds {len(rounds)} --write`"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()

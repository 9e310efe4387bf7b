"""recipes/control.py's config, checked before anything is built: one line per mistake, naming the key, the
value and what is allowed (configs/control.yaml); every key that sets a loop or an allocation is bounded.

`validate_control_config(cfg)` checks the config, the task's env parameters (by constructing the env, which
checks its own; no reset, nothing rendered) and that `out` is a folder the tool may write into;
`claim_output_folder(cfg)` opens the output folder (`acvg_rl.reporting.output_folder`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator
from omegaconf import DictConfig, OmegaConf

from acvg_rl.config_rules import (BOOL, FINITE, TEXT, ConfigError, Rule, check, check_all, check_device, fail,
                                  integer, is_int, is_number, list_of, lookup, number, one_of, optional, resolve,
                                  subset_of)
from acvg_rl.control.episodes import GOAL_TASK_IDS
from acvg_rl.control.mpc import WARM_STARTS
from acvg_rl.control.planners import PLANNERS, PRIORS
from acvg_rl.control.references import REFERENCE_POLICIES
from acvg_rl.envs.ego_corridor import MAX_IMAGE_SIZE
from acvg_rl.reporting.output_folder import OutputFolder, check_output_folder

CONFIG_FILE = "configs/control.yaml"
TOOL = "control"
#: What recipes/control.py writes into `out`: never over a file of these names it did not write.
OUTPUTS = ("control.json", "episodes.csv", "control.md", "control.rrd", f"{TOOL}_config.yaml", "progress.jsonl")
MAX_RUNS = 32
MAX_EPISODES = 10_000
MAX_SEED = 2 ** 31 - 1
MAX_THREADS = 1024
MAX_CONTEXT = 64
MAX_PLAN_HORIZON = 100
MAX_CANDIDATES = 1024
MAX_OPTIM_STEPS = 100
#: candidates x horizon: the imagined frames of one planning iteration (memory: frames and model states).
MAX_IMAGINED_FRAMES = 4096
MAX_TEMPERATURE = 1000.0
MAX_POOL = 64


def _image_size(v: Any) -> bool:
    return v is None or (is_int(v) and 8 <= v <= MAX_IMAGE_SIZE and v % 8 == 0)


def validate_control_config(cfg: DictConfig) -> None:
    """Refuse a config recipes/control.py cannot run with (a ConfigError of one line), before anything is built."""
    c = resolve(cfg)
    check_all(c, {
        "runs": list_of(TEXT, max_len=MAX_RUNS),
        "references": subset_of(REFERENCE_POLICIES),
        "planners": subset_of(PLANNERS),
        "episodes": integer(1, MAX_EPISODES),
        "seed": integer(0, MAX_SEED),
        "image_size": (_image_size, f"null or a multiple of 8 in [8, {MAX_IMAGE_SIZE}]"),
        "out": TEXT,
        "overwrite": BOOL,
        "num_threads": optional(integer(1, MAX_THREADS)),
        "progress": BOOL,
        "channels_last": BOOL,
        "action_normalizers": optional(list_of(number(0, strict=True), min_len=2, max_len=2)),
        "record.enabled": BOOL,
        "record.controller": optional(TEXT),
    }, CONFIG_FILE)
    check_device(c)
    if lookup(c, "precision", CONFIG_FILE) not in ("fp32", "auto", "bf16"):
        raise ConfigError(f"config precision={c['precision']}: expected fp32, auto or bf16")
    if not c["runs"] and not c["references"]:
        raise fail("runs", [], "at least one run (or a reference in references=[...])")
    if (c["runs"] or "copy_last" in c["references"]) and not c["planners"]:
        raise fail("planners", [], f"at least one of {', '.join(PLANNERS)} for the MPC rows")
    check(c, "record.episode", integer(0, c["episodes"] - 1), CONFIG_FILE)
    _check_mpc(c)
    _check_score(c)
    check_goal_task(c, image_size=c["image_size"])
    check_output_folder(c["out"], TOOL, overwrite=c["overwrite"], outputs=OUTPUTS)


def _check_mpc(c: dict) -> None:
    ok, _ = integer(2, MAX_CONTEXT)
    check(c, "mpc.context", (ok, f"an integer >= 2 and <= {MAX_CONTEXT} (K-1 frames warm the model up, the K-th "
                                 f"is now)"), CONFIG_FILE)
    horizon = check(c, "mpc.horizon", integer(1, MAX_PLAN_HORIZON), CONFIG_FILE)
    candidates = check(c, "mpc.candidates", integer(1, MAX_CANDIDATES), CONFIG_FILE)
    top_k = check(c, "mpc.top_k", integer(1), CONFIG_FILE)
    if top_k > candidates:
        raise fail("mpc.top_k", top_k, f"at most mpc.candidates={candidates}")
    optim_steps = check(c, "mpc.optim_steps", integer(0, MAX_OPTIM_STEPS), CONFIG_FILE)
    if candidates * horizon > MAX_IMAGINED_FRAMES:
        raise ConfigError(f"config mpc.candidates={candidates} x mpc.horizon={horizon}: {candidates * horizon} "
                          f"imagined frames per planning iteration, expected at most {MAX_IMAGINED_FRAMES}")
    mpc = lookup(c, "mpc", CONFIG_FILE)
    optional_rules: dict[str, Rule] = {  # keys of the planner set-up; each checked when the config has it
        "temperature": number(0, strict=True, high=MAX_TEMPERATURE),
        "warm_start": one_of(*WARM_STARTS),
        "compile": BOOL,
        "speed_weight": FINITE,
        "priors": subset_of(PRIORS),
        "action_bounds": optional(list_of(list_of(FINITE, min_len=2, max_len=2), min_len=2, max_len=2)),
    }
    for key, rule in optional_rules.items():
        if key in mpc:
            check(c, f"mpc.{key}", rule, CONFIG_FILE)
    if optim_steps == 0 and set(mpc.get("priors", ["none"])) != {"actor"}:
        raise fail("mpc.optim_steps", 0, "at least 1, or 0 with mpc.priors=[actor] only (no search: the actor's "
                                         "own action)")


def _check_score(c: dict) -> None:
    score = c.get("score")
    if score is None:
        return
    rules: dict[str, Rule] = {
        "clearance_weight": FINITE, "goal_weight": FINITE, "pool": integer(1, MAX_POOL),
        "floor_rows": number(0, strict=True, high=0.5), "floor_cols": number(0, strict=True, high=1.0),
    }
    for key, rule in rules.items():
        if isinstance(score, dict) and key in score:
            check(c, f"score.{key}", rule, CONFIG_FILE)


def check_goal_task(c: dict, config_file: str = CONFIG_FILE, image_size: int | None = None,
                    max_steps: int | None = None) -> None:
    """A config's task group (configs/task/): a goal task id, a step budget (at most `max_steps` if given) and
    plain values, which the task's env then checks itself when constructed (no reset, nothing rendered)."""
    task = dict(lookup(c, "task", config_file))
    env_id = task.pop("id", None)
    if env_id not in GOAL_TASK_IDS:
        raise fail("task.id", env_id, f"one of {', '.join(GOAL_TASK_IDS)} (task=goal | turn_goal)")
    check(c, "task.max_steps", integer(1, max_steps), config_file)
    for key, value in task.items():  # plain numbers (or a [low, high] range), before the env sees them
        ranged = isinstance(value, list) and len(value) == 2 and all(map(is_number, value))
        if not (value is None or isinstance(value, (bool, str)) or is_number(value) or ranged):
            raise fail(f"task.{key}", value, "a finite number (or a [low, high] range of two)")
    env_class = load_env_creator(gym.spec(env_id).entry_point)
    try:  # the env checks its own parameters (bounds on routes, pedestrians, radii) when constructed
        env = env_class(image_size=image_size or 64, **task)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"config task ({env_id}): {str(e).splitlines()[0]}") from None
    env.close()


def claim_output_folder(cfg: DictConfig) -> OutputFolder:
    """`out`, claimed for the control run, with the resolved config staged in it as control_config.yaml."""
    folder = OutputFolder.claim(cfg.out, TOOL, overwrite=bool(cfg.overwrite), outputs=OUTPUTS)
    (folder.staging / f"{TOOL}_config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return folder

"""Every agent-recipe command the README and docs/ show (recipes/control.py, train_policy.py, train_model_free.py)
passes its recipe's config check as written: a documented key that was renamed, or a value out of range, fails here."""

import importlib.util
import re
import shlex
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from acvg_rl.control.config_check import validate_control_config

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: recipe -> its hydra config
RECIPES = {"control": "control", "train_policy": "policy", "train_model_free": "model_free"}


def _commands() -> list[tuple[str, str, list[str]]]:
    found = []
    for page in PAGES:
        for block in re.findall(r"```bash\n(.*?)```", page.read_text(), re.S):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.split("#", 1)[0].strip()
                m = re.match(r"python recipes/(\w+)\.py(.*)", line)
                if m and m.group(1) in RECIPES and "$" not in line:  # shell arithmetic: left to the shell
                    found.append((page.name, m.group(1), shlex.split(m.group(2))))
    return found


COMMANDS = _commands()


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"{name}_recipe", ROOT / "recipes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_pages_show_commands_of_each_agent_recipe():
    assert {recipe for _, recipe, _ in COMMANDS} == set(RECIPES)


@pytest.mark.parametrize("page, recipe, overrides", COMMANDS, ids=[f"{p}:{r}:{i}" for i, (p, r, _) in
                                                                    enumerate(COMMANDS)])
def test_a_documented_command_passes_its_recipes_config_check(page, recipe, overrides, tmp_path):
    overrides = [o for o in overrides if not o.startswith("out=")] + [f"out={tmp_path / 'out'}"]
    if recipe == "train_policy" and not any(o.startswith("run=") for o in overrides):
        overrides.append(f"run={tmp_path / 'run'}")
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(config_name=RECIPES[recipe], overrides=overrides)
    if recipe == "control":
        validate_control_config(cfg)
    else:
        _load(recipe).check_config(cfg)

"""Package layering: a lower package never imports a higher one, not even lazily inside a function.

envs (the simulator) < data (episodes, the recorder, datasets); models (networks) < world_model (their
composition, rollout and imagination env)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"envs": "acvg_rl.data", "models": "acvg_rl.world_model"}


def _imports(path: Path) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_packages_do_not_import_higher_ones(package):
    upper = FORBIDDEN[package]
    bad = [f"{path.relative_to(ROOT)}:{line} imports {module}"
           for path in sorted((ROOT / "acvg_rl" / package).rglob("*.py"))
           for line, module in _imports(path) if module == upper or module.startswith(upper + ".")]
    assert not bad, bad


def test_importing_lower_packages_loads_no_higher_one():
    code = ("import sys, acvg_rl.envs, acvg_rl.models; "
            "print(sorted(m for m in sys.modules if m.startswith(('acvg_rl.data', 'acvg_rl.world_model'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "PATH": ""})
    assert out.stdout.strip() == "[]"

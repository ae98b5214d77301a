"""The import contract of docs/architecture.md: every module imports only from its own layer or
the layers below it (robot -> world -> fields -> control -> agents -> global_planning -> trajopt
-> planners -> sim -> bench / viz -> cli), read from the source's AST (module-level and
function-level imports alike)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "icf_jax"

# Layer of each top-level part of the package; equal numbers may not import each other unless
# they are the same part (bench and viz are siblings).
LAYERS = {
    "_pytree": 0,
    "_files": 0,
    "_sums": 0,
    "_vector_math": 0,
    "runtime": 0,
    "robot": 1,
    "world": 2,
    "fields": 3,
    "control": 4,
    "agents": 5,
    "global_planning": 6,
    "trajopt": 7,
    "planners": 8,
    "sim": 9,
    "bench": 10,
    "viz": 10,
    "cli": 11,
}


def _part(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    return rel.parts[0]


def _imported_parts(path: Path) -> list[tuple[int, str]]:
    """(line, top-level part of icf_jax) for every import of the package in ``path``."""
    tree = ast.parse(path.read_text())
    package_parts = path.relative_to(PACKAGE).parent.parts
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the module's package
                base = package_parts[: len(package_parts) - (node.level - 1)]
                if node.level - 1 > len(package_parts):
                    continue
                target = [*base, *(node.module.split(".") if node.module else [])]
                if not target:  # "from . import x" at the package root
                    target = [node.names[0].name]
            elif node.module and node.module.split(".")[0] == "icf_jax":
                target = node.module.split(".")[1:]
            else:
                continue
            if target:
                found.append((node.lineno, target[0]))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "icf_jax" and len(parts) > 1:
                    found.append((node.lineno, parts[1]))
    return found


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE)


def test_every_part_has_a_layer():
    parts = {_part(p) for p in MODULES}
    assert parts <= set(LAYERS), f"parts without a layer: {sorted(parts - set(LAYERS))}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_only_downward(path):
    own = _part(path)
    bad = [
        f"line {line}: {own} (layer {LAYERS[own]}) imports {part} (layer {LAYERS[part]})"
        for line, part in _imported_parts(path)
        if part != own and LAYERS.get(part, -1) >= LAYERS[own]
    ]
    assert not bad, "\n".join(bad)


def test_public_api_table_matches_its_imports():
    """``icf_jax._API`` (what loads on first use) lists exactly the names the TYPE_CHECKING
    imports give type checkers, each from the same module; every name resolves."""
    import icf_jax

    tree = ast.parse((PACKAGE / "__init__.py").read_text())
    imported = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            for alias in node.names:
                imported[alias.asname or alias.name] = "." + (node.module or "")
    assert imported == icf_jax._API
    for name in imported:
        assert getattr(icf_jax, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        icf_jax.nope  # noqa: B018


def test_the_planner_worker_plans_without_jax():
    """The OMPL worker's modules plan (primitives and a sensed map alike) in a fresh interpreter
    without importing JAX: ``jax`` is not in ``sys.modules`` afterwards."""
    import subprocess
    import sys

    code = """
import sys
import numpy as np
from icf_jax.global_planning import worker  # noqa: F401  (the worker process's own import)
from icf_jax.global_planning.ompl_plan import PlanRequest, plan
from icf_jax.global_planning.validity import MapSnapshot
from icf_jax.robot.source import PANDA_HOME, panda_source
from icf_jax.world.obstacles import Obstacle
goal = tuple(float(x) for x in PANDA_HOME + 0.3)
start = tuple(float(x) for x in PANDA_HOME)
ball = (Obstacle("sphere", (0.05,), (0.6, 0.4, 0.6)),)
r1 = plan(PlanRequest(panda_source(), ball, start, goal, "rrtconnect", 2.0))
far = np.full((4, 4, 4, 3), 9.0)  # every cell's nearest point beyond the grid: an empty map
empty = MapSnapshot(far, (-2.0, -2.0, -2.0), 1.0, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
r2 = plan(PlanRequest(panda_source(), (), start, goal, "rrtconnect", 2.0, sensed=empty))
print(r1.status, r2.status, "jax" in sys.modules)
"""
    cmd = [sys.executable, "-c", code]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["solved", "solved", "False"], out.stdout

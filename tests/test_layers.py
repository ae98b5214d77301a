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

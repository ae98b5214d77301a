"""The code base passes its linters and the type checker (as the README promises)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "args",
    [
        ["ruff", "check", "icf_jax", "scripts", "tests"],
        ["ruff", "format", "--check", "icf_jax", "scripts", "tests"],
        ["mypy", "icf_jax", "scripts"],
    ],
    ids=["ruff-check", "ruff-format", "mypy"],
)
def test_tool_passes(args):
    result = subprocess.run(
        [sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_docs_named_in_the_code_exist():
    """Every ``docs/NAME[.md]`` a module names is a page of docs/ (a pointer to a missing page
    was in agents/cost.py until 2026-12-14)."""
    import re

    missing = []
    for path in sorted((ROOT / "icf_jax").rglob("*.py")):
        for name in re.findall(r"\bdocs/([A-Za-z_]+)(?:\.md)?\b", path.read_text()):
            if name in {"data", "img"}:
                continue
            if not (ROOT / "docs" / f"{name}.md").exists():
                missing.append(f"{path.relative_to(ROOT)}: docs/{name}")
    assert not missing, missing

"""Shared test harness: float64 on for references, a persistent compilation cache, models."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax

# A persistent compilation cache, also for the `icf` subprocesses the CLI tests start. Every
# program is kept, however quick to compile: a cold suite compiled ~6,000 eager operations
# (~50 ms each, ~300 s of its ~2,000 CPU-s), and the two xdist workers and the subprocesses
# then share them.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".jax_cache")
)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
# The XLA flags `icf run` uses (reassociated, vectorised sums among them), so that in-process
# tests cover the numerics users get; set before the CPU backend starts.
from icf_jax.runtime import set_xla_flags  # noqa: E402

set_xla_flags()
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs",
    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import icf_jax as ij  # noqa: E402
from icf_jax.robot.source import MBM_PANDA_SITES  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"
DATA = Path(__file__).resolve().parent / "data"  # shipped: tests/data/README.md
PANDA_URDF = DATA / "panda_mbm" / "panda_spherized.urdf"
# every MotionBenchMaker problem where ../shared is beside the clone, else the shipped few
SHARED_MBM = SHARED / "data" / "mbm" / "problems"
MBM = SHARED_MBM if SHARED_MBM.is_dir() else DATA / "mbm" / "problems"
needs_shared = pytest.mark.skipif(
    not (SHARED / "data").is_dir(),
    reason=f"needs the project's shared data at {SHARED / 'data'} (not part of a clone)",
)

URDF_SITES = dict(MBM_PANDA_SITES)


def assert_close(actual, expected, tol: float) -> None:
    """Max-abs closeness that also rejects NaN/inf in either argument."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, (actual.shape, expected.shape)
    assert np.all(np.isfinite(actual)), "non-finite values in result"
    assert np.all(np.isfinite(expected)), "non-finite values in reference"
    err = np.max(np.abs(actual - expected)) if actual.size else 0.0
    assert err <= tol, f"max abs error {err:.3e} > {tol:.1e}"


def random_configs(model: ij.RobotModel, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.q_lower), model.q_lower, -np.pi)
    hi = np.where(np.isfinite(model.q_upper), model.q_upper, np.pi)
    return rng.uniform(lo, hi, size=(n, model.num_joints))


@pytest.fixture(scope="session")
def panda_mj() -> mujoco.MjModel:
    return ij.panda_mjmodel()


@pytest.fixture(scope="session")
def urdf_mj() -> mujoco.MjModel:
    return ij.load_mjmodel(PANDA_URDF, sites=URDF_SITES)


@pytest.fixture(scope="session")
def ur5e_mj() -> mujoco.MjModel:
    return ij.ur5e_source().mjmodel()


def run_icf(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run the installed ``icf`` command (or ``python -m icf_jax.cli``) as a user would."""
    exe = shutil.which("icf")
    cmd = [exe, *args] if exe else [sys.executable, "-m", "icf_jax.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=timeout)

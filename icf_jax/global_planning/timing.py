"""Timing a joint-space path: the configurations at every period along it (NumPy, host side).

Each segment takes the longer of its end-effector length at ``v_max`` and its largest joint step
at that joint's ``dq_max``; used to execute a global plan open loop and as the reference of
ICF's plan-following agents.
"""

from __future__ import annotations

import numpy as np


def time_path(
    path: np.ndarray, ee: np.ndarray, dq_max: np.ndarray, v_max: float, dt: float
) -> np.ndarray:
    """Joint positions at every control period along ``path`` (k, n) with end-effector
    positions ``ee`` (k, 3); ends exactly at the last state."""
    seg_t = np.maximum(
        np.linalg.norm(np.diff(ee, axis=0), axis=1) / v_max,
        np.max(np.abs(np.diff(path, axis=0)) / dq_max, axis=1),
    )
    times = np.concatenate([[0.0], np.cumsum(seg_t)])
    samples = np.arange(0.0, times[-1], dt)
    out = np.stack([np.interp(samples, times, path[:, i]) for i in range(path.shape[1])], 1)
    return np.concatenate([out, path[-1:]])

"""Benchmark: wall time of one real-robot control command (paper: 0.014-0.058 ms, C++).

One command = forward kinematics and Jacobians of the embedded Panda, the circular-field,
repulsive and fallback forces of 5 control points (end effector + 4 body points) from a cloud of
N points, the VLC attraction and priority weights, the damped pseudo-inverse control law and the
limits. icf_jax runs it as one jitted call (constants closed over; low-latency settings of
``icf_jax.runtime``); the baseline is a plain NumPy implementation of the same step (vectorised
over points; kinematics from C MuJoCo). Compile time is reported apart. Results go to
docs/benchmarks.md.

    python scripts/bench_control.py [--sizes 250 1000 4000] [--no-write]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import icf_jax as ij
from icf_jax.bench.report import device_description, today, update_section
from icf_jax.control import DEFAULTS, control_command, make_params
from icf_jax.runtime import configure_low_latency
from icf_jax.world.cloud import PointCloud, cloud_at, cloud_template
from icf_jax.world.primitives import Obstacle

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
P = DEFAULTS


def scene_cloud(n: int) -> PointCloud:
    """Exactly n points on a box and a ball in front of the robot (all within reach)."""
    obs = [
        Obstacle("box", (0.08, 0.15, 0.1), (0.45, 0.1, 0.45)),
        Obstacle("sphere", (0.08,), (0.35, -0.25, 0.55)),
    ]
    for spacing in np.geomspace(0.1, 0.002, 60):
        try:
            tpl = cloud_template(obs, spacing, capacity=100_000)
        except ij.ObstacleError:
            continue
        if int(tpl.valid.sum()) >= n:
            break
    cloud = cloud_at(tpl, ij.stack_obstacles(obs), 0.0)
    keep = np.random.default_rng(0).permutation(int(tpl.valid.sum()))[:n]
    return PointCloud(
        points=cloud.points[keep],
        normals=cloud.normals[keep],
        velocities=cloud.velocities[keep] + jnp.array([0.0, -0.2, 0.0]),  # moving obstacles
        obstacle_id=cloud.obstacle_id[keep],
        valid=jnp.ones(n, bool),
        rigid=True,
    )


# ---- the NumPy baseline -----------------------------------------------------------------------


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 1e-9), n[..., 0]


def _perp(v, u):
    return v * np.sum(u * u, -1, keepdims=True) - np.sum(v * u, -1, keepdims=True) * u


class NumpyController:
    def __init__(self, mj: mujoco.MjModel, field: np.ndarray, goal_pos, goal_rot, model):
        self.mj, self.d = mj, mujoco.MjData(mj)
        self.ee = mj.site("ee").id
        self.cps = [i for i in range(mj.nsite) if mj.site(i).name.startswith("cp_")]
        self.field, self.goal_pos, self.goal_rot = field, goal_pos, goal_rot
        self.lo, self.hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
        self.dq_max = np.asarray(model.dq_max)
        self.jp, self.jr = np.zeros((3, 7)), np.zeros((3, 7))

    def command(self, q, dq, pts, nrm, vel, ids):
        m, d = self.mj, self.d
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self.jp, self.jr, self.ee)
        jee = np.vstack([self.jp, self.jr])
        jcp = []
        for s in self.cps:
            mujoco.mj_jacSite(m, d, self.jp, None, s)
            jcp.append(self.jp.copy())
        jcp = np.array(jcp)
        x = np.vstack([d.site_xpos[self.ee], d.site_xpos[self.cps]])  # (5, 3)
        twist = jee @ dq
        xd = np.vstack([twist[:3], jcp @ dq])
        dvec = pts[None] - x[:, None]  # (5, n, 3)
        d_hat, dist = _unit(dvec)
        mask = (np.sum(nrm[None] * dvec, -1) < 0) & (dist <= P["d_range"])
        dd_hat, speed = _unit(vel[None] - xd[:, None])
        fade = np.minimum(1.0, speed / P["v_min"])
        cur = np.cross(nrm[None], self.field[:, ids])
        w_cf = mask * fade * P["k_cf"] / np.maximum(dist, 1e-3)
        amp = 0.5 * (1 + np.tanh(P["alpha"] - P["beta"] * dist))
        count = np.maximum(mask.sum(1), 1)[:, None]
        f_cf = np.sum(_perp(cur, dd_hat) * w_cf[..., None], 1) / count
        f_rep = np.sum(_perp(-d_hat, dd_hat) * (mask * fade * amp)[..., None], 1) / count
        f = f_cf + P["k_rep"] * f_rep * (np.arange(5) > 0)[:, None]
        # attraction with priority weights
        ee_pos, ee_rot = x[0], d.site_xmat[self.ee].reshape(3, 3)
        xd_des = P["k_p"] / P["k_v"] * (self.goal_pos - ee_pos)
        f_vlc = -P["k_v"] * (xd[0] - min(1.0, P["v_max"] / np.linalg.norm(xd_des)) * xd_des)
        dall = np.linalg.norm(pts - ee_pos, axis=1)
        k = int(np.argmin(dall))
        dmin, xc, vc = dall[k], pts[k], vel[k]
        if dmin <= P["d_range"]:
            w1 = 1 - np.exp(-np.sqrt(dmin) / P["d_range"])
            w2 = min(1.0, (1 - _unit(self.goal_pos - ee_pos)[0] @ _unit(xc - ee_pos)[0]) ** 2)
            closing = (xd[0] - vc) @ _unit(xc - ee_pos)[0]
            w = w1 * w2 * (1 - np.exp(-(dmin / max(closing, 1e-6)) / P["tau"]))
        else:
            w = 1.0
        far = np.linalg.norm(self.goal_pos - ee_pos) > P["xi"]
        slow = np.linalg.norm(xd[0]) <= P["v_min"] and far
        kv = (0.0 if xd[0] @ f_vlc < 0 else 1.0) if slow else w
        r = self.goal_rot @ ee_rot.T
        angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
        v = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        e_rot = v * (angle / max(np.sin(angle), 1e-9))
        w_des = P["k_p_rot"] / P["k_v_rot"] * e_rot
        nu = min(1.0, P["w_max"] / max(np.linalg.norm(w_des), 1e-12))
        f_rot = -P["k_v_rot"] * (twist[3:] - nu * w_des)
        f_ee = np.concatenate([f[0] + kv * f_vlc, f_rot])
        # control law
        jjt = jee @ jee.T
        det = max(np.linalg.det(jjt), 0.0)
        lam2 = P["lambda_0"] ** 2 * (1 - det / P["m_0"] ** 2) if det < P["m_0"] ** 2 else 0.0
        pinv = jee.T @ np.linalg.inv(jjt + (lam2 + 1e-9) * np.eye(6))
        low = np.maximum(0, self.lo + P["jla_margin"] - q)
        high = np.maximum(0, q - (self.hi - P["jla_margin"]))
        qdd = pinv @ f_ee + np.einsum("kin,ki->n", jcp, f[1:]) + P["k_jla"] * (low - high)
        qd = pinv @ twist + qdd * P["dt"]
        qd = qd * min(1.0, np.min(self.dq_max / np.maximum(np.abs(qd), 1e-12)))
        return (np.clip(q + qd * P["dt"], self.lo, self.hi) - q) / P["dt"]


def median_time(fn, reps: int, *args) -> tuple[float, float]:
    """Median and 10th percentile [s] of ``reps`` calls (the spread shows machine noise)."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), float(np.percentile(times, 10))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[250, 1000, 4000])
    parser.add_argument("--reps", type=int, default=2000)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    configure_low_latency()  # before any computation (icf_jax.runtime)
    device = device_description()
    print(f"device: {device}")
    mj = ij.panda_mjmodel()
    model = ij.panda()
    goal_pos = jnp.array([0.45, -0.3, 0.35])
    goal_rot = jnp.asarray(np.diag([1.0, -1.0, -1.0]), jnp.float32)
    q = jnp.asarray(ij.PANDA_HOME + 0.1, jnp.float32)
    dq = jnp.asarray(np.linspace(-0.3, 0.3, 7), jnp.float32)
    rng = np.random.default_rng(1)
    rows = []
    for n in args.sizes:
        cloud = scene_cloud(n)
        params = make_params(model, 2, "cf-fixed")
        field = rng.normal(size=params.field.shape)
        field /= np.linalg.norm(field, axis=-1, keepdims=True)
        params = params.replace(field=jnp.asarray(field, jnp.float32))

        def command(q, dq, points, normals, velocities, params=params, cloud=cloud):
            c = cloud.replace(points=points, normals=normals, velocities=velocities)
            return control_command(params, model, q, dq, c, goal_pos, goal_rot, jnp.float32(0)).dq

        fn = jax.jit(command)
        a = (q, dq, cloud.points, cloud.normals, cloud.velocities)
        t0 = time.perf_counter()
        got = np.asarray(jax.block_until_ready(fn(*a)))
        compile_s = time.perf_counter() - t0
        t_jax, p10_jax = median_time(lambda *x, fn=fn: jax.block_until_ready(fn(*x)), args.reps, *a)

        ref = NumpyController(mj, field, np.asarray(goal_pos), np.asarray(goal_rot), model)
        na = (
            np.asarray(q, float),
            np.asarray(dq, float),
            np.asarray(cloud.points, float),
            np.asarray(cloud.normals, float),
            np.asarray(cloud.velocities, float),
            np.asarray(cloud.obstacle_id),
        )
        expected = ref.command(*na)
        diff = float(np.max(np.abs(got - expected)))
        t_np, _ = median_time(ref.command, max(50, args.reps // 10), *na)
        rows.append((n, compile_s, t_jax * 1e3, p10_jax * 1e3, t_np * 1e3, diff))
        print(
            f"n={n}: compile {compile_s:.2f} s, icf_jax {t_jax * 1e3:.3f} ms, "
            f"NumPy {t_np * 1e3:.3f} ms, max |diff| {diff:.1e} rad/s"
        )

    lines = [
        "| cloud points | icf_jax compile [s] | icf_jax command, median [ms] | 10th percentile "
        "[ms] | NumPy command [ms] | speed-up | max abs diff [rad/s] |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n, c, tj, p10, tn, diff in rows:
        lines.append(
            f"| {n} | {c:.2f} | {tj:.3f} | {p10:.3f} | {tn:.3f} | {tn / tj:.1f}x | {diff:.1e} |"
        )
    body = "\n".join(
        [
            f"### One control command on {jax.default_backend().upper()}",
            "",
            "Median wall time of one real-robot control command, 5 control points, method "
            "`cf-fixed` (the reactive part of ICF), moving obstacles "
            "(`python scripts/bench_control.py`).",
            f"Device: {device}. Date: {today()}.",
            "",
            *lines,
            "",
            "The paper's C++ planner: 0.014-0.058 ms per command on a 16-core Ryzen 9 5950X.",
        ]
    )
    print(body)
    if not args.no_write:
        update_section(DOCS, f"control-{jax.default_backend()}", body, "Benchmarks")
        print(f"wrote {DOCS}")


if __name__ == "__main__":
    main()

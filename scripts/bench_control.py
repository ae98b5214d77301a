"""Benchmark: wall time of one real-robot control command (paper: 0.014-0.058 ms, C++).

One command = forward kinematics and Jacobians of the embedded Panda, the circular-field,
repulsive and fallback forces of the control points (the end effector and the body points)
from a cloud of N points, the VLC attraction and priority weights, the damped pseudo-inverse
control law and the limits. icf_jax runs it as one jitted call (constants closed over;
low-latency settings of ``icf_jax.runtime``); the baseline is a plain NumPy implementation of
the same step (vectorised over points; kinematics from C MuJoCo). Compile time is reported
apart. Results go to docs/benchmarks.md.

Large clouds (``--large 1000 10000 100000``): raw points on a static bookshelf (a sensor's view of
a MotionBenchMaker-like scene), timed three ways in one process: every raw point (the path
without culling), and the public ``Controller.command`` on the voxel-downsampled cloud with its
range-culling index, beside the bare jitted call of the same. The per-frame work (downsampling
and the index build) is timed apart: a static scene pays it once, a camera once per frame.

    python scripts/bench_control.py [--sizes 250 1000 4000] [--large 1000 10000 100000]
        [--no-write]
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
from icf_jax.planners.reactive import Controller
from icf_jax.runtime import configure_low_latency
from icf_jax.world.cloud import PointCloud, cloud_at, cloud_template
from icf_jax.world.downsample import default_voxel, voxel_downsample
from icf_jax.world.neighbours import build_index, fitted, gather, robot_grid
from icf_jax.world.obstacles import Obstacle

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
    valid = np.flatnonzero(np.asarray(tpl.valid))  # the template's valid slots (blocks padded)
    keep = valid[np.random.default_rng(0).permutation(len(valid))[:n]]
    return PointCloud(
        points=cloud.points[keep],
        normals=cloud.normals[keep],
        velocities=cloud.velocities[keep] + jnp.array([0.0, -0.2, 0.0]),  # moving obstacles
        obstacle_id=cloud.obstacle_id[keep],
        valid=jnp.ones(n, bool),
    )


SHELF = [
    Obstacle("box", (0.15, 0.01, 0.4), (0.55, -0.35, 0.4)),
    Obstacle("box", (0.15, 0.01, 0.4), (0.55, 0.35, 0.4)),
    Obstacle("box", (0.15, 0.35, 0.01), (0.55, 0.0, 0.2)),
    Obstacle("box", (0.15, 0.35, 0.01), (0.55, 0.0, 0.45)),
    Obstacle("box", (0.15, 0.35, 0.01), (0.55, 0.0, 0.7)),
    Obstacle("box", (0.01, 0.35, 0.4), (0.71, 0.0, 0.4)),
    Obstacle("box", (0.5, 0.6, 0.01), (0.5, 0.0, -0.01)),
]


def shelf_cloud(n: int, seed: int = 0) -> PointCloud:
    """n raw points spread uniformly over the shelf's surfaces (at rest), exact normals."""
    tpl = cloud_template(SHELF, 0.004, capacity=400_000)
    full = cloud_at(tpl, ij.stack_obstacles(SHELF), 0.0)
    valid = np.flatnonzero(np.asarray(tpl.valid))  # the template's valid slots (blocks padded)
    keep = valid[np.random.default_rng(seed).choice(len(valid), size=n, replace=n > len(valid))]
    return PointCloud(
        points=full.points[keep],
        normals=full.normals[keep],
        velocities=jnp.zeros((n, 3), jnp.float32),
        obstacle_id=full.obstacle_id[keep],
        valid=jnp.ones(n, bool),
        still=True,
    )


def in_shelf(model) -> jnp.ndarray:
    """A configuration with the hand between the shelf's two lower boards (IK; every control
    point then has shelf points within d_range)."""
    goal = np.array([0.5, 0.0, 0.33])
    forward = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # hand z along +x
    res = ij.solve_ik(model, goal, forward, jnp.asarray(ij.PANDA_HOME, jnp.float32))
    return jnp.asarray(res.q, jnp.float32)


def large_clouds(sizes, reps: int, model, goal_pos, goal_rot, dq) -> list[str]:
    """Markdown rows of the large-cloud comparison (module docstring)."""
    q = in_shelf(model)
    kin = ij.forward_kinematics(model, q)
    print(f"hand at {np.round(np.asarray(kin.ee_pos), 3).tolist()}")
    params = make_params(model, len(SHELF), "cf-fixed")
    field = np.random.default_rng(2).normal(size=params.field.shape)
    params = params.replace(field=jnp.asarray(field, jnp.float32))
    voxel = default_voxel(model)
    spec = robot_grid(model, radius=float(params.d_range))
    ctrl = Controller(model, params, np.asarray(goal_pos), np.asarray(goal_rot))
    # kept lists: an index with room for the skin, and a motion of ~3 mm of the hand per command
    # (0.3 m/s at 100 Hz) over which the lists are reused and rebuilt
    spec_skin = robot_grid(model, radius=float(params.d_range) + SKIN)
    ctrl_kept = Controller(model, params, np.asarray(goal_pos), np.asarray(goal_rot), skin=SKIN)
    motion = _motion(model, q, 0.003, reps)
    fb = jnp.float32(0)

    def command(q, dq, cloud, index=None):
        return control_command(params, model, q, dq, cloud, goal_pos, goal_rot, fb, index).dq

    all_points, culled = jax.jit(command), jax.jit(command)
    build = jax.jit(build_index, static_argnames="spec")
    rows = []
    for n in sizes:
        raw = shelf_cloud(n)
        t0 = time.perf_counter()
        jax.block_until_ready(all_points(q, dq, raw))
        compile_all = time.perf_counter() - t0
        t_all, _ = median_time(lambda c: jax.block_until_ready(all_points(q, dq, c)), reps, raw)
        kept = int(voxel_downsample(raw, voxel).valid.sum())
        capacity = max(1024, -(-kept // 1024) * 1024)  # a sensor's fixed capacity
        down = voxel_downsample(raw, voxel, capacity)
        index = fitted(jax.block_until_ready(build(down, spec=spec)))
        t_down, _ = median_time(lambda c, k=capacity: voxel_downsample(c, voxel, k), 20, raw)
        t_build, _ = median_time(lambda c: fitted(build(c, spec=spec)), 20, down)
        t0 = time.perf_counter()
        want = np.asarray(all_points(q, dq, down))
        got = np.asarray(culled(q, dq, down, index))
        compile_cull = time.perf_counter() - t0
        t_bare, _ = median_time(
            lambda c, i: jax.block_until_ready(culled(q, dq, c, i)), reps, down, index
        )
        seen = np.asarray(
            jax.jit(gather)(index, jnp.concatenate([kin.ee_pos[None], kin.cp_pos])).valid.sum(-1)
        )
        print(f"  candidates per control point {seen.tolist()}")
        qn, dqn = np.asarray(q, float), np.asarray(dq, float)
        public = ctrl.command(qn, dqn, down, index=index)
        t_pub, _ = median_time(ctrl.command, reps, qn, dqn, down, False, index)
        index_s = fitted(build(down, spec=spec_skin))
        t_kept, t_kept_mean, rebuilds, d_kept = _along(
            ctrl_kept, motion, dqn, down, index_s, all_points
        )
        diff = float(max(np.max(np.abs(got - want)), np.max(np.abs(public - want)), d_kept))
        print(
            f"n={n}: all raw points {t_all * 1e3:.3f} ms; downsampled to {kept} "
            f"({t_down * 1e3:.2f} ms), index {t_build * 1e3:.2f} ms; culled: public "
            f"{t_pub * 1e3:.3f} ms, bare {t_bare * 1e3:.3f} ms; kept lists median "
            f"{t_kept * 1e3:.3f} ms, mean {t_kept_mean * 1e3:.3f} ms, {rebuilds} rebuilds; "
            f"|diff| {diff:.1e}"
        )
        rows.append(
            f"| {n} | {t_all * 1e3:.3f} | {kept} | {t_down * 1e3:.2f} | {t_build * 1e3:.2f} | "
            f"{t_pub * 1e3:.3f} | {t_bare * 1e3:.3f} | {t_kept * 1e3:.3f} / "
            f"{t_kept_mean * 1e3:.3f} | {100 * rebuilds / len(motion):.0f} | "
            f"{t_all / t_kept:.1f}x | "
            f"{compile_all:.1f} / {compile_cull:.1f} | {diff:.1e} |"
        )
    return [
        "| raw points | all raw points [ms] | after voxel downsampling | downsampling [ms] | "
        "index build and budget [ms] | culled, `Controller.command` [ms] | culled, bare jitted "
        "call [ms] | kept lists, `Controller.command` along the motion, median / mean [ms] | "
        "list rebuilds per 100 commands "
        "| speed-up (kept lists, median) | compile all / culled [s] | max abs diff [rad/s] |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
    ]


SKIN = 0.02  # [m] the kept lists' skin


def _motion(model, q, step: float, n: int) -> list[np.ndarray]:
    """n configurations from ``q`` along a fixed joint direction, the hand moving ~``step`` [m]
    per configuration (scaled by the end-effector Jacobian at q)."""
    kin = ij.forward_kinematics(model, q)
    jac = np.asarray(ij.jacobians(model, kin).ee[:3], np.float64)
    direction = np.linspace(1.0, -1.0, model.num_joints)
    direction *= step / np.linalg.norm(jac @ direction)
    q0 = np.asarray(q, np.float64)
    # back and forth, so a long run stays near the shelf configuration
    return [q0 + direction * (k % 50 if (k // 50) % 2 == 0 else 50 - k % 50) for k in range(n)]


def _along(ctrl, motion, dq, cloud, index, reference):
    """Median and mean time of ``ctrl.command`` along ``motion``, its list rebuilds, and the
    largest difference from ``reference`` (the all-points jitted command) on a sample."""
    for qm in motion:  # one pass first: compiles, and grows the lists' slots where they must
        ctrl.command(qm, dq, cloud, index=index)
    start = ctrl.rebuilds
    times = []
    for qm in motion:
        t0 = time.perf_counter()
        ctrl.command(qm, dq, cloud, index=index)
        times.append(time.perf_counter() - t0)
    rebuilds = ctrl.rebuilds - start
    diff = 0.0
    for qm in motion[:: max(1, len(motion) // 20)]:
        want = np.asarray(
            reference(jnp.asarray(qm, jnp.float32), jnp.asarray(dq, jnp.float32), cloud)
        )
        diff = max(diff, float(np.max(np.abs(ctrl.command(qm, dq, cloud, index=index) - want))))
    return float(np.median(times)), float(np.mean(times)), rebuilds, diff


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
        x = np.vstack([d.site_xpos[self.ee], d.site_xpos[self.cps]])  # (k, 3)
        twist = jee @ dq
        xd = np.vstack([twist[:3], jcp @ dq])
        dvec = pts[None] - x[:, None]  # (k, n, 3)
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
        f = f_cf + P["k_rep"] * f_rep * (np.arange(len(x)) > 0)[:, None]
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
    parser.add_argument("--large", type=int, nargs="*", default=[1000, 10_000, 100_000])
    parser.add_argument("--reps", type=int, default=2000)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    configure_low_latency()  # before any computation (icf_jax.runtime)
    # the compile column is a cold compile: programs are not loaded from the persistent cache
    jax.config.update("jax_enable_compilation_cache", False)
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

        ctrl = Controller(model, params, np.asarray(goal_pos), np.asarray(goal_rot))
        qn, dqn = np.asarray(q, float), np.asarray(dq, float)
        t0 = time.perf_counter()
        public = ctrl.command(qn, dqn, cloud)  # compiles; checks the cloud once
        compile_s = time.perf_counter() - t0
        t_pub, _ = median_time(ctrl.command, args.reps, qn, dqn, cloud)
        # the jitted function the public command wraps, on the cloud as it keeps it
        bare = ctrl._call_args(ctrl._joints(qn, dqn))
        fn = ctrl._fn
        got = np.asarray(fn(*bare))
        timed = lambda *x, f=fn: jax.block_until_ready(f(*x))  # noqa: E731
        t_jax, p10_jax = median_time(timed, args.reps, *bare)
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
        diff = float(max(np.max(np.abs(got - expected)), np.max(np.abs(public - expected))))
        t_np, _ = median_time(ref.command, max(50, args.reps // 10), *na)
        rows.append((n, compile_s, t_pub * 1e3, t_jax * 1e3, p10_jax * 1e3, t_np * 1e3, diff))
        print(
            f"n={n}: compile {compile_s:.2f} s, Controller.command {t_pub * 1e3:.3f} ms, bare "
            f"jitted {t_jax * 1e3:.3f} ms, NumPy {t_np * 1e3:.3f} ms, max |diff| {diff:.1e} rad/s"
        )

    lines = [
        "| cloud points | icf_jax compile [s] | `Controller.command`, median [ms] | bare jitted "
        "call, median [ms] | its 10th percentile [ms] | NumPy command [ms] | speed-up (public) "
        "| max abs diff [rad/s] |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n, c, tp, tj, p10, tn, diff in rows:
        lines.append(
            f"| {n} | {c:.2f} | {tp:.3f} | {tj:.3f} | {p10:.3f} | {tn:.3f} | {tn / tp:.1f}x | "
            f"{diff:.1e} |"
        )
    body = "\n".join(
        [
            f"### One control command on {jax.default_backend().upper()}",
            "",
            "Median wall time of one real-robot control command, "
            f"{model.num_cps + 1} control points, method "
            "`cf-fixed` (the reactive part of ICF), moving obstacles "
            "(`python scripts/bench_control.py`): the public `Controller.command` (NumPy in, "
            "validation on) beside the bare jitted call it wraps.",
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
    if not args.large:
        return
    large = large_clouds(args.large, max(200, args.reps // 4), model, goal_pos, goal_rot, dq)
    body = "\n".join(
        [
            f"### Large clouds on {jax.default_backend().upper()}: voxel downsampling and range "
            "culling",
            "",
            "Raw points at rest on a bookshelf with a floor (7 boxes), the hand between two "
            f"boards, method `cf-fixed`, {model.num_cps + 1} control points; the all-points "
            "command on every raw "
            "point against the public "
            "`Controller.command` on the voxel-downsampled cloud (voxel = the median collision-"
            f"sphere radius, {default_voxel(model) * 100:.1f} cm) with its range-culling index "
            "(`python scripts/bench_control.py --large ...`). Downsampling and the index build "
            "are per cloud (once for a static scene, once per camera frame); the diff compares "
            "the culled commands with the all-points command on the same downsampled cloud. "
            f"Kept lists (`world.skin`, skin {SKIN * 100:.0f} cm, an index of radius d_range + "
            "skin): the public command along a motion of the hand of ~3 mm per command (0.3 "
            "m/s at 100 Hz, back and forth over 15 cm), the lists reused while every control "
            "point stays within the skin of where they were built and rebuilt (inside the "
            "timed call) when one leaves it (timed on a second pass over the motion: the first "
            "compiles and grows the slots); speed-up = all raw points / kept lists' median.",
            f"Device: {device}. Date: {today()}.",
            "",
            *large,
        ]
    )
    print(body)
    if not args.no_write:
        update_section(DOCS, f"control-large-{jax.default_backend()}", body, "Benchmarks")
        print(f"wrote {DOCS}")


if __name__ == "__main__":
    main()

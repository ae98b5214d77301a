"""``icf demo``: the embedded Panda's kinematics (or a model's) and the timing of jitted FK +
Jacobians."""

from __future__ import annotations

import argparse
import time

import numpy as np

from .common import integer


def add(sub) -> None:
    demo = sub.add_parser("demo", help="kinematics demo on the embedded Panda (or --model)")
    demo.add_argument(
        "--model", help="MJCF or URDF file with an 'ee' site (default: embedded Panda)"
    )
    demo.add_argument(
        "--batch", type=integer(1, 1 << 20), default=1024, help="batch size for the vmap timing"
    )
    demo.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    import jax
    import jax.numpy as jnp

    from ..robot.kinematics import forward_kinematics, jacobians
    from ..robot.model import RobotModel
    from ..robot.source import PANDA_HOME, load_mjmodel, panda_mjmodel

    mj = load_mjmodel(args.model) if args.model else panda_mjmodel()
    model = RobotModel.from_mjmodel(mj, dtype=jnp.float32)
    q = PANDA_HOME if model.num_joints == 7 and not args.model else np.zeros(model.num_joints)
    q = np.clip(q, model.q_lower, model.q_upper).astype(np.float32)

    print(
        f"robot '{model.name}': {model.num_joints} joints, {model.num_bodies} bodies, "
        f"{model.num_spheres} collision spheres, control points {list(model.cp_names)}"
    )
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()})")

    def fk_jac(q):
        kin = forward_kinematics(model, q)
        return kin, jacobians(model, kin)

    single = jax.jit(fk_jac)
    t0 = time.perf_counter()
    kin, jac = jax.block_until_ready(single(q))
    compile_s = time.perf_counter() - t0
    np.set_printoptions(precision=4, suppress=True)
    print(f"q = {q}")
    print(f"end effector position [m]: {np.asarray(kin.ee_pos)}")
    print(f"end effector rotation:\n{np.asarray(kin.ee_rot)}")
    print(f"control points [m]:\n{np.asarray(kin.cp_pos)}")
    print(f"end-effector Jacobian (linear over angular):\n{np.asarray(jac.ee)}")

    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        out = single(q)
    jax.block_until_ready(out)
    per_call_us = (time.perf_counter() - t0) / n * 1e6

    batch = args.batch
    qs = (
        np.random.default_rng(0)
        .uniform(
            np.asarray(model.q_lower), np.asarray(model.q_upper), size=(batch, model.num_joints)
        )
        .astype(np.float32)
    )
    batched = jax.jit(jax.vmap(fk_jac))
    t0 = time.perf_counter()
    jax.block_until_ready(batched(qs))
    batch_compile_s = time.perf_counter() - t0
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        out = batched(qs)
    jax.block_until_ready(out)
    batch_s = (time.perf_counter() - t0) / reps
    print(
        f"FK + Jacobians, one configuration: compile {compile_s:.2f} s, "
        f"run {per_call_us:.1f} us per call (incl. dispatch)"
    )
    print(
        f"FK + Jacobians, batch of {batch}: compile {batch_compile_s:.2f} s, run "
        f"{batch_s * 1e3:.2f} ms ({batch / batch_s:,.0f} configurations/s)"
    )
    return 0

"""One control step as a pure function, and rollouts with ``lax.scan``.

``step(params, state, world) -> state`` computes the joint velocity command of the control law
(``icf_jax.control.control_command``) and integrates it as the paper's kinematic simulation
does: q(t+1) = q(t) + qd_cmd dT, qd(t+1) = qd_cmd. The real robot and every predictive agent run
this same function; agents differ only in ``params`` (gains and the field vectors
``field[cp, obstacle]``, control point 0 being the end effector), which is a pytree so batches
can be ``vmap``-ed over it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._pytree import PyTree
from ..control import Command, ControlParams, control_command
from ..robot.model import RobotModel
from ..world.scene import World, scene_cloud


class RobotState(PyTree):
    """Joint positions [rad], velocities [rad/s], time [s], fallback switch (1.0 = on)."""

    q: Float[Array, " n"]
    dq: Float[Array, " n"]
    t: Float[Array, ""]
    fallback: Float[Array, ""]


def initial_state(model: RobotModel, q, fallback: bool = False) -> RobotState:
    q = jnp.asarray(q, dtype=model.dtype)
    return RobotState(
        q=q,
        dq=jnp.zeros_like(q),
        t=jnp.zeros((), model.dtype),
        fallback=jnp.asarray(float(fallback), model.dtype),
    )


def step_with_command(
    params: ControlParams, state: RobotState, world: World
) -> tuple[RobotState, Command]:
    """One control period: sense the cloud at t, command, integrate; also the command."""
    params = jax.tree.map(jnp.asarray, params)  # host (NumPy) parameters, e.g. a pool agent's
    params = at_reference(params, state.t)
    cloud = scene_cloud(world, state.t)
    cmd = control_command(
        params,
        world.model,
        state.q,
        state.dq,
        cloud,
        world.goal_pos,
        world.goal_rot,
        state.fallback,
        world.index,
    )
    new = state.replace(q=state.q + cmd.dq * params.dt, dq=cmd.dq, t=state.t + params.dt)
    return new, cmd


def at_reference(params: ControlParams, t: Float[Array, ""]) -> ControlParams:
    """``params`` with q_posture set to the plan-following reference at time ``t`` (linear
    between waypoints, held at the last) and dq_ref to its mean velocity over the step
    [t, t + dt]: with it a velocity-level follower lands on the reference exactly, across
    waypoints and at its end alike. Unchanged unless ``params.track`` is on."""
    q_ref = _reference(params, t)
    follow = params.track > 0.5
    dq_ref = (_reference(params, t + params.dt) - q_ref) / params.dt
    return params.replace(
        q_posture=jnp.where(follow, q_ref, params.q_posture),
        dq_ref=jnp.where(follow, dq_ref, 0.0),
    )


def _reference(params: ControlParams, t: Float[Array, ""]) -> Float[Array, " n"]:
    num = params.ref_path.shape[0]
    s = jnp.clip((t - params.ref_t0) / params.ref_dt, 0.0, num - 1.0)
    i = jnp.minimum(jnp.floor(s).astype(jnp.int32), num - 2)
    a, b = params.ref_path[i], params.ref_path[i + 1]
    return a + (s - i) * (b - a)


def step(params: ControlParams, state: RobotState, world: World) -> RobotState:
    """One control period: sense the cloud at t, command, integrate (pure, jittable)."""
    return step_with_command(params, state, world)[0]


def rollout(
    params: ControlParams, state: RobotState, world: World, num_steps: int
) -> tuple[RobotState, RobotState]:
    """``num_steps`` steps with ``lax.scan``: the final state and the stacked states."""

    def body(s, _):
        s = step(params, s, world)
        return s, s

    return jax.lax.scan(body, state, None, length=num_steps)

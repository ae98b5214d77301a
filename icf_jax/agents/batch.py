"""Predictive agents: every agent rolled out at once with ``vmap(lax.scan(step))``.

An agent is the robot in a snapshot of the world (obstacles move on with their current
velocities) driven by one ``ControlParams`` — gains and the field vectors ``field[cp, obstacle]``.
A batch is the same pytrees with a leading agent axis; its size, the obstacle capacity and the
number of steps are static, so new agents, new field vectors or a moved scene reuse the
compilation (tested). The trace of each agent holds what the cost function needs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._pytree import PyTree
from ..control import ControlParams, manipulability
from ..robot.kinematics import forward_kinematics, jacobians
from ..world.distance_map import map_distance
from ..world.obstacles import MOTIONS
from ..world.primitives import ObstacleSet, obstacle_states, scene_signed_distance
from ..world.scene import World
from .rollout import RobotState, step


def snapshot_world(world: World, t: Float[Array, ""]) -> World:
    """The world as the agents see it at time ``t``: every obstacle at its current position,
    moving on at its current velocity (the paper's prediction model); agent time restarts at 0."""
    pos, vel = obstacle_states(world.obstacles, t)
    obs: ObstacleSet = world.obstacles.replace(
        pos0=pos,
        velocity=vel,
        motion_kind=jnp.full_like(world.obstacles.motion_kind, MOTIONS.index("constant")),
    )
    distance = world.distance
    if distance is not None:  # its movers' time in agent time
        distance = distance.replace(t0=distance.t0 - t)
    return world.replace(obstacles=obs, distance=distance)


class AgentTrace(PyTree):
    """Per-step record of one agent's prediction (steps on the leading axis)."""

    q: Float[Array, "t n"]
    ee_pos: Float[Array, "t 3"]
    ee_rot: Float[Array, "t 3 3"]
    cp_pos: Float[Array, "t k 3"]  # body control points
    # exact distance of the end effector (row 0) and each body control point to each obstacle
    # (the primitives, also with a sensor: CFP's bookkeeping per obstacle has no sensed twin)
    cp_distance: Float[Array, "t k1 num_obstacles"]
    # min over robot spheres of (exact SDF to the primitives or the sensed map's distance - radius)
    clearance: Float[Array, " t"]
    manipulability: Float[Array, " t"]  # sqrt(det(J J^T)) of the end-effector Jacobian


def _record(
    state: RobotState, positions: Float[Array, "num_obstacles 3"], world: World
) -> AgentTrace:
    """The trace of one state; ``positions``: the obstacles' at ``state.t``."""
    model = world.model
    kin = forward_kinematics(model, state.q)
    jac = jacobians(model, kin).ee
    if world.distance is None:
        sdf = scene_signed_distance(world.obstacles, positions, kin.sphere_pos)
        clearance = jnp.min(sdf.T - model.sphere_radius[None, :])
    else:  # a sensor's map: what the cameras saw, not the primitives
        d = map_distance(world.distance, kin.sphere_pos, state.t)
        clearance = jnp.min(d - model.sphere_radius)
    points = jnp.concatenate([kin.ee_pos[None], kin.cp_pos])
    return AgentTrace(
        q=state.q,
        ee_pos=kin.ee_pos,
        ee_rot=kin.ee_rot,
        cp_pos=kin.cp_pos,
        cp_distance=scene_signed_distance(world.obstacles, positions, points),
        clearance=clearance,
        manipulability=manipulability(jac),
    )


def predict(
    params: ControlParams, state: RobotState, world: World, num_steps: int, unroll: int = 1
) -> tuple[RobotState, AgentTrace]:
    """Roll one agent out for ``num_steps`` steps; the trace includes the start state.

    The loop carries only the state; the trace (kinematics, exact clearance, manipulability) is
    computed afterwards for all steps at once, one batched pass instead of small per-step
    kernels (measured on a MotionBenchMaker shelf, 18 agents x 40 steps on 2 CPU cores: the
    per-step record took about half of the batch's time). The loop also writes out the
    obstacles' positions at each step: computed in the record's pass, XLA fused the motion
    model (all four kinds, selected) into every (sphere, obstacle) distance and evaluated it
    again for each (docs/benchmarks.md). ``unroll`` steps per loop iteration
    (``lax.scan``'s unroll): on a GPU, where every loop iteration costs kernel launches and a
    loop-condition check, a larger value trades compile time for run time."""

    def where(s: RobotState) -> Array:
        return obstacle_states(world.obstacles, s.t)[0]

    def body(s, _):
        s = step(params, s, world)
        return s, (s, where(s))

    final, visited = jax.lax.scan(body, state, None, length=num_steps, unroll=unroll)
    states, positions = jax.tree.map(
        lambda a, b: jnp.concatenate([a[None], b]), (state, where(state)), visited
    )
    return final, jax.vmap(_record, in_axes=(0, 0, None))(states, positions, world)


def predict_batch(
    params: ControlParams, state: RobotState, world: World, num_steps: int, unroll: int = 1
) -> tuple[RobotState, AgentTrace]:
    """:func:`predict` for a batch: ``params`` and ``state`` carry a leading agent axis, the
    world is shared."""
    return jax.vmap(predict, in_axes=(0, 0, None, None, None))(
        params, state, world, num_steps, unroll
    )


def stack_agents(items: list) -> PyTree:
    """Stack a list of equal-structure pytrees (params or states) along a new agent axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *items)

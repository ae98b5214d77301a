"""The cost of an agent's predicted trajectory (lower is better), evaluated on the batch.

    cost = k_goal ||x_T - x_goal|| + k_rot ||e_R,T|| + k_path sum ||x_t+1 - x_t||
         + k_safe / max(min_t clearance_t, 1 mm)
         + k_joint mean_t sum_i max(0, m - dist_i(q_t, limit))^2
         + k_manip mean_t 1 / (manipulability_t + 1e-3)
         + k_ws sum_t ||excursion of x_t outside the workspace box||^2
         + k_collision (T - t_c) / T   if the trace collides first at step t_c (of T steps)

(x the end effector, clearance the judge-equivalent exact distance between the robot's spheres
and the primitives). The first four terms and the workspace term follow public circular-field
planners (the project's design notes, ALGORITHM.md section 3, "Predictive agents"; summarised in
docs/planners.md, "The agent pool"); joint-limit proximity and low manipulability are added for
a manipulator. The collision penalty falls with the time of the first collision, so that among
predictions that all collide (an obstacle predicted at constant velocity may sweep through every
one) the one that stays free longest wins. Weights are a pytree, so batches can vary them too.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._pytree import PyTree
from ..robot.so3 import rotation_error
from ..world.scene import World
from .batch import AgentTrace


class CostWeights(PyTree):
    k_goal: Float[Array, ""]
    k_rot: Float[Array, ""]
    k_path: Float[Array, ""]
    k_safe: Float[Array, ""]
    k_joint: Float[Array, ""]
    joint_margin: Float[Array, ""]  # rad
    k_manip: Float[Array, ""]
    k_ws: Float[Array, ""]
    k_collision: Float[Array, ""]
    workspace_low: Float[Array, " 3"]
    workspace_high: Float[Array, " 3"]


def default_cost_weights(dtype=jnp.float32) -> CostWeights:
    """Starting values: k_goal 100, k_path 10, k_ws 10 (public CF planners), k_safe 0.01."""

    def f(v):
        return jnp.asarray(v, dtype)

    return CostWeights(
        k_goal=f(100.0),
        k_rot=f(10.0),
        k_path=f(10.0),
        k_safe=f(0.01),
        k_joint=f(10.0),
        joint_margin=f(0.1),
        k_manip=f(0.01),
        k_ws=f(10.0),
        k_collision=f(1e4),
        workspace_low=f([-0.9, -0.9, 0.0]),
        workspace_high=f([0.9, 0.9, 1.2]),
    )


class CostTerms(PyTree):
    """The weighted terms of :func:`trajectory_cost` and their sum ``total``."""

    goal: Float[Array, ""]
    rotation: Float[Array, ""]
    path: Float[Array, ""]
    safety: Float[Array, ""]
    joint_limits: Float[Array, ""]
    manipulability: Float[Array, ""]
    workspace: Float[Array, ""]
    collision: Float[Array, ""]
    total: Float[Array, ""]


def trajectory_cost(trace: AgentTrace, world: World, w: CostWeights) -> CostTerms:
    """Cost of one agent's trace (vmap it over a batch of traces)."""
    model = world.model
    goal = w.k_goal * jnp.linalg.norm(trace.ee_pos[-1] - world.goal_pos)
    rot = w.k_rot * jnp.linalg.norm(rotation_error(world.goal_rot, trace.ee_rot[-1]))
    path = w.k_path * jnp.sum(jnp.linalg.norm(jnp.diff(trace.ee_pos, axis=0), axis=-1))
    min_clear = jnp.min(trace.clearance)
    safety = w.k_safe / jnp.maximum(min_clear, 1e-3)
    to_limit = jnp.minimum(trace.q - model.q_lower, model.q_upper - trace.q)
    joint = w.k_joint * jnp.mean(jnp.sum(jnp.maximum(0.0, w.joint_margin - to_limit) ** 2, -1))
    manip = w.k_manip * jnp.mean(1.0 / (trace.manipulability + 1e-3))
    excursion = jnp.maximum(0.0, w.workspace_low - trace.ee_pos) + jnp.maximum(
        0.0, trace.ee_pos - w.workspace_high
    )
    ws = w.k_ws * jnp.sum(excursion**2)
    hits = trace.clearance < 0.0
    steps = trace.clearance.shape[0]
    first = jnp.where(jnp.any(hits), jnp.argmax(hits), steps)
    collision = w.k_collision * (steps - first) / steps
    total = goal + rot + path + safety + joint + manip + ws + collision
    return CostTerms(
        goal=goal,
        rotation=rot,
        path=path,
        safety=safety,
        joint_limits=joint,
        manipulability=manip,
        workspace=ws,
        collision=collision,
        total=total,
    )

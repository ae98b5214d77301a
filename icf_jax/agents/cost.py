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

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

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


class CostStats(PyTree):
    """What the cost needs of a trace, in a form that merges: a prediction made in chunks
    (the paper's n_ps steps at a time) has the cost of the whole trace from its chunks' stats
    (:func:`merge_stats`). Distances in m."""

    samples: Float[Array, ""]  # trace samples counted
    goal_distance: Float[Array, ""]  # end effector to goal at the last sample
    rotation_error: Float[Array, ""]  # norm of the orientation error at the last sample
    path: Float[Array, ""]  # end-effector path length
    min_clearance: Float[Array, ""]
    joint_sum: Float[Array, ""]  # sum over samples of the squared joint-limit proximity
    manip_sum: Float[Array, ""]  # sum over samples of 1 / (manipulability + 1e-3)
    ws_sum: Float[Array, ""]  # sum of squared workspace excursions
    first_hit: Float[Array, ""]  # samples before the first colliding one (= samples if none)


@jax.jit
def trace_stats(
    trace: AgentTrace, world: World, w: CostWeights, skip_first: Bool[Array, ""] | bool = False
) -> CostStats:
    """The stats of one trace; ``skip_first`` leaves its first sample out of the per-sample
    sums (a chunk continuing a trace starts at that trace's last sample)."""
    model = world.model
    dtype = trace.clearance.dtype
    keep = jnp.ones(trace.clearance.shape, dtype).at[0].set(jnp.where(skip_first, 0.0, 1.0))
    to_limit = jnp.minimum(trace.q - model.q_lower, model.q_upper - trace.q)
    joint = jnp.sum(jnp.maximum(0.0, w.joint_margin - to_limit) ** 2, -1)
    excursion = jnp.maximum(0.0, w.workspace_low - trace.ee_pos) + jnp.maximum(
        0.0, trace.ee_pos - w.workspace_high
    )
    hits = (trace.clearance < 0.0) & (keep > 0)
    samples = jnp.sum(keep)
    first = jnp.where(jnp.any(hits), jnp.sum(keep * (jnp.cumsum(hits) == 0)), samples)
    return CostStats(
        samples=samples,
        goal_distance=jnp.linalg.norm(trace.ee_pos[-1] - world.goal_pos),
        rotation_error=jnp.linalg.norm(rotation_error(world.goal_rot, trace.ee_rot[-1])),
        path=jnp.sum(jnp.linalg.norm(jnp.diff(trace.ee_pos, axis=0), axis=-1)),
        min_clearance=jnp.min(jnp.where(keep > 0, trace.clearance, jnp.inf)),
        joint_sum=jnp.sum(keep * joint),
        manip_sum=jnp.sum(keep / (trace.manipulability + 1e-3)),
        ws_sum=jnp.sum(keep[:, None] * excursion**2),
        first_hit=first.astype(dtype),
    )


def empty_stats(dtype=jnp.float32) -> CostStats:
    """The stats of no trace: :func:`merge_stats` (empty, s) is s."""
    zero = jnp.zeros((), dtype)
    return CostStats(
        samples=zero,
        goal_distance=zero,
        rotation_error=zero,
        path=zero,
        min_clearance=jnp.full((), jnp.inf, dtype),
        joint_sum=zero,
        manip_sum=zero,
        ws_sum=zero,
        first_hit=zero,
    )


@jax.jit
def merge_stats(a: CostStats, b: CostStats) -> CostStats:
    """The stats of trace ``a`` continued by trace ``b``."""
    return CostStats(
        samples=a.samples + b.samples,
        goal_distance=b.goal_distance,
        rotation_error=b.rotation_error,
        path=a.path + b.path,
        min_clearance=jnp.minimum(a.min_clearance, b.min_clearance),
        joint_sum=a.joint_sum + b.joint_sum,
        manip_sum=a.manip_sum + b.manip_sum,
        ws_sum=a.ws_sum + b.ws_sum,
        first_hit=jnp.where(a.first_hit < a.samples, a.first_hit, a.samples + b.first_hit),
    )


@jax.jit
def stats_cost(s: CostStats, w: CostWeights) -> CostTerms:
    """The weighted terms of the module docstring's cost from a trace's stats."""
    goal = w.k_goal * s.goal_distance
    rot = w.k_rot * s.rotation_error
    path = w.k_path * s.path
    safety = w.k_safe / jnp.maximum(s.min_clearance, 1e-3)
    joint = w.k_joint * s.joint_sum / s.samples
    manip = w.k_manip * s.manip_sum / s.samples
    ws = w.k_ws * s.ws_sum
    collision = w.k_collision * (s.samples - s.first_hit) / s.samples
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


@jax.jit
def trajectory_cost(trace: AgentTrace, world: World, w: CostWeights) -> CostTerms:
    """Cost of one agent's trace (vmap it over a batch of traces)."""
    return stats_cost(trace_stats(trace, world, w), w)

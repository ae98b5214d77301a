"""STOMP (Kalakrishnan et al. 2011): stochastic trajectory optimisation, all noisy rollouts at once.

One iteration samples ``K`` noisy copies of the trajectory with noise ``N(0, R^-1)`` (smooth,
zero at the fixed ends), costs every waypoint of every copy (:func:`~.cost.obstacle_costs` plus the
joint-limit penalty, vmapped over the copies), turns the per-waypoint costs into probabilities
``exp(-h (S - min S) / (max S - min S))`` over the copies, and moves the trajectory by the
probability-weighted noise smoothed with ``M`` (``R^-1`` with each column scaled to a maximum of
``1/T``), as in the paper's Table 1. Everything is one jitted function of static shapes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._pytree import PyTree, static
from .cost import (
    TrajectoryProblem,
    finite_difference_matrix,
    full_path,
    limit_cost,
    obstacle_costs,
    smoothness,
)


class StompState(PyTree):
    """The trajectory, the sampling matrices and the iteration's random key."""

    theta: Float[Array, "T n"]
    noise_chol: Float[Array, "T T"]  # Cholesky factor of the scaled R^-1
    smoother: Float[Array, "T T"]  # M
    key: Array
    rollouts: int = static()
    sensitivity: float = static()  # h of the probability mapping


def stomp_init(
    problem: TrajectoryProblem,
    theta: Float[Array, "T n"],
    seed: int = 0,
    rollouts: int = 32,
    noise_std: float = 0.25,
    sensitivity: float = 10.0,
) -> StompState:
    """Sampling matrices for ``problem.num_waypoints``: noise with at most ``noise_std`` [rad]."""
    a = finite_difference_matrix(problem.num_waypoints)
    r_inv = np.linalg.inv(a.T @ a)
    cov = r_inv / np.max(np.diag(r_inv)) * noise_std**2
    smoother = r_inv / (np.max(r_inv, axis=0, keepdims=True) * problem.num_waypoints)
    dtype = problem.q_start.dtype
    return StompState(
        theta=jnp.asarray(theta, dtype),
        noise_chol=jnp.asarray(np.linalg.cholesky(cov), dtype),
        smoother=jnp.asarray(smoother, dtype),
        key=jax.random.PRNGKey(seed),
        rollouts=rollouts,
        sensitivity=sensitivity,
    )


def _waypoint_costs(problem: TrajectoryProblem, theta: Float[Array, "T n"]) -> Float[Array, " T"]:
    path = full_path(problem, theta)
    obstacle, _ = obstacle_costs(problem, path)
    return (obstacle + limit_cost(problem.model, path))[1:-1]


@jax.jit
def stomp_iteration(
    problem: TrajectoryProblem, state: StompState
) -> tuple[StompState, Float[Array, ""], Float[Array, ""]]:
    """One STOMP update; returns the new state, its total cost and its minimum clearance [m]."""
    key, sub = jax.random.split(state.key)
    t, n = state.theta.shape
    z = jax.random.normal(sub, (state.rollouts, t, n), state.theta.dtype)
    noise = jnp.einsum("ij,kjn->kin", state.noise_chol, z)  # smooth along the trajectory
    costs = jax.vmap(lambda e: _waypoint_costs(problem, state.theta + e))(noise)  # (K, T)
    lo, hi = costs.min(axis=0), costs.max(axis=0)
    weights = jnp.exp(-state.sensitivity * (costs - lo) / jnp.maximum(hi - lo, 1e-12))
    prob = weights / jnp.sum(weights, axis=0)
    delta = state.smoother @ jnp.einsum("kt,ktn->tn", prob, noise)
    theta = state.theta + delta
    path = full_path(problem, theta)
    obstacle, clearance = obstacle_costs(problem, path)
    total = jnp.sum(obstacle + limit_cost(problem.model, path)) + smoothness(problem, theta)
    return state.replace(theta=theta, key=key), total, jnp.min(clearance)

"""CHOMP-style gradient descent on the trajectory cost with an optax optimiser.

CHOMP (Ratliff et al. 2009) descends smoothness + obstacle cost with the gradient preconditioned
by ``R^-1``; here the same idea runs through optax: the gradient of
:func:`~.cost.trajectory_cost` (exact, by JAX autodiff through the kinematics and the signed
distances) is preconditioned by ``R^-1`` (so an update bends the whole trajectory smoothly rather
than one waypoint) and fed to any optax optimiser (default Adam). ``chomp_steps`` runs a fixed
number of steps in one jitted ``lax.scan``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from .cost import TrajectoryProblem, finite_difference_matrix, full_path, obstacle_costs
from .cost import trajectory_cost as _cost


def preconditioner(num_waypoints: int, dtype=jnp.float32) -> Float[Array, "T T"]:
    """``R^-1`` scaled to a unit maximum (so the learning rate keeps its meaning in rad)."""
    a = finite_difference_matrix(num_waypoints)
    r_inv = np.linalg.inv(a.T @ a)
    return jnp.asarray(r_inv / np.max(r_inv), dtype)


def default_optimizer(learning_rate: float = 0.02) -> optax.GradientTransformation:
    """Adam with a global-norm clip: the obstacle gradient is large right at a surface."""
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adam(learning_rate))


@partial(jax.jit, static_argnames=("optimizer", "steps"))
def chomp_steps(
    problem: TrajectoryProblem,
    theta: Float[Array, "T n"],
    opt_state: optax.OptState,
    precond: Float[Array, "T T"],
    optimizer: optax.GradientTransformation,
    steps: int = 10,
) -> tuple[Float[Array, "T n"], optax.OptState, Float[Array, ""], Float[Array, ""]]:
    """``steps`` optimiser steps; returns the trajectory, optimiser state, cost and minimum
    clearance [m] after the last step."""
    grad_fn = jax.value_and_grad(lambda th: _cost(problem, th))

    def body(carry, _):
        th, st = carry
        value, grad = grad_fn(th)
        updates, st = optimizer.update(precond @ grad, st, th)
        return (optax.apply_updates(th, updates), st), value

    (theta, opt_state), values = jax.lax.scan(body, (theta, opt_state), None, length=steps)
    _, clearance = obstacle_costs(problem, full_path(problem, theta))
    return theta, opt_state, values[-1], jnp.min(clearance)

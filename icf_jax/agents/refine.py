"""Gradient refinement of an agent: optax steps on its field vectors through the rollout.

Every rollout is a pure JAX function, so the cost of an agent's prediction is differentiable in
its parameters. :func:`smooth_cost` is :func:`~.cost.trajectory_cost` with smooth surrogates for
its two hard switches (both exact in the limit ``temperature -> 0``):

- the minimum clearance (safety term) becomes a soft minimum ``-tau logsumexp(-c_t / tau)``;
- the collision penalty ``(T - t_first) / T`` becomes ``mean_t (1 - s_t)`` with the survival
  ``s_t = prod_{u <= t} (1 - sigmoid(-c_u / tau))`` (for indicator hits this is the same number).

The rollout itself keeps its switches (facing and range filters of the cloud, the velocity
limit): the gradient is that of the piece the prediction lies on. :func:`refine` runs ``steps``
optimiser steps on the field vectors ``b`` (unit length kept by projecting each vector back onto
the sphere after a step; zero vectors — pairs without a field — stay zero) in one jitted
``lax.scan``, and returns the refined parameters with the smooth and the exact cost of every
iterate, so a caller can keep the best.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float

from .._pytree import PyTree
from ..control import ControlParams
from ..world.scene import World
from .batch import AgentTrace, predict, snapshot_world
from .cost import CostTerms, CostWeights, trajectory_cost
from .rollout import RobotState


@jax.jit
def smooth_cost(
    trace: AgentTrace, world: World, w: CostWeights, temperature: float = 0.005
) -> Float[Array, ""]:
    """:func:`~.cost.trajectory_cost` with the smooth surrogates of the module docstring."""
    return _smooth_total(trajectory_cost(trace, world, w), trace, w, temperature)


def _smooth_total(
    exact: CostTerms, trace: AgentTrace, w: CostWeights, tau: float
) -> Float[Array, ""]:
    """The smooth total from the exact terms (so a caller needing both computes them once)."""
    c = trace.clearance
    soft_min = -tau * jax.nn.logsumexp(-c / tau)
    safety = w.k_safe / jnp.maximum(soft_min, 1e-3)
    hit = jax.nn.sigmoid(-c / tau)
    survival = jnp.cumprod(1.0 - hit)
    collision = w.k_collision * jnp.mean(1.0 - survival)
    return exact.total - exact.safety - exact.collision + safety + collision


def _unit_rows(field: Array, like: Array) -> Array:
    """Each vector of ``field`` at unit length; zero where ``like`` (the start) is zero."""
    norm = jnp.linalg.norm(field, axis=-1, keepdims=True)
    keep = jnp.linalg.norm(like, axis=-1, keepdims=True) > 0
    return jnp.where(keep, field / jnp.maximum(norm, 1e-9), 0.0)


class RefineResult(PyTree):
    """The refined parameters (the last iterate) and the cost of every iterate (0: the start)."""

    params: ControlParams
    smooth: Float[Array, " steps+1"]
    exact: Float[Array, " steps+1"]


@partial(jax.jit, static_argnames=("optimizer", "steps", "horizon"))
def refine(
    params: ControlParams,
    state: RobotState,
    world: World,
    weights: CostWeights,
    optimizer: optax.GradientTransformation,
    steps: int = 10,
    horizon: int = 40,
    temperature: float = 0.005,
) -> RefineResult:
    """``steps`` optax steps on ``params.field`` from the real ``state`` in the snapshot of
    ``world`` at ``state.t`` (the agents' prediction model); see the module docstring."""
    snap = snapshot_world(world, state.t)
    start = state.replace(t=jnp.zeros_like(state.t))
    field0 = params.field

    def costs(field):
        _, trace = predict(params.replace(field=field), start, snap, horizon)
        exact = trajectory_cost(trace, snap, weights)
        return _smooth_total(exact, trace, weights, temperature), exact.total

    grad_fn = jax.value_and_grad(costs, has_aux=True)

    def body(carry, _):
        field, opt_state = carry
        (value, exact), grad = grad_fn(field)
        grad = jnp.where(jnp.isfinite(grad), grad, 0.0)  # a NaN gradient moves nothing
        updates, opt_state = optimizer.update(grad, opt_state, field)
        field = _unit_rows(optax.apply_updates(field, updates), field0)
        return (field, opt_state), (value, exact)

    (field, _), (smooth, exact) = jax.lax.scan(
        body, (field0, optimizer.init(field0)), None, length=steps
    )
    last_smooth, last_exact = costs(field)
    return RefineResult(
        params=params.replace(field=field),
        smooth=jnp.concatenate([smooth, last_smooth[None]]),
        exact=jnp.concatenate([exact, last_exact[None]]),
    )

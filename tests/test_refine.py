"""Gradient refinement of agents: the smooth surrogate cost, its gradient against finite
differences, and optax steps that keep field vectors unit length and lower the cost."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from icf_jax.agents.batch import predict
from icf_jax.agents.cost import default_cost_weights, trajectory_cost
from icf_jax.agents.refine import smooth_cost
from icf_jax.agents.rollout import initial_state
from icf_jax.control import make_params
from icf_jax.world.cloud import cloud_template
from icf_jax.world.primitives import stack_obstacles
from icf_jax.world.scenarios import load_scenario
from icf_jax.world.scene import World


@pytest.fixture(scope="module")
def small():
    """static1 in float64 with a coarse cloud, an agent with random unit field vectors."""
    sc = load_scenario("static1-compact")
    model = sc.robot.model(jnp.float64)
    world = World(
        model=model,
        template=cloud_template(sc.obstacles, 0.1, 128, dtype=jnp.float64),
        obstacles=stack_obstacles(sc.obstacles, dtype=jnp.float64),
        goal_pos=jnp.asarray(sc.goal_pos),
        goal_rot=jnp.asarray(sc.goal_rot),
    )
    params = make_params(model, world.obstacles.capacity, "cf-fixed", dt=0.05)
    field = np.random.default_rng(0).normal(size=params.field.shape)
    field /= np.linalg.norm(field, axis=-1, keepdims=True)
    params = params.replace(field=jnp.asarray(field))
    return sc, world, params, initial_state(model, sc.q_start)


@pytest.mark.slow
def test_smooth_cost_is_the_exact_cost_in_the_limit(small):
    _, world, params, state = small
    weights = default_cost_weights(jnp.float64)
    _, trace = predict(params, state, world, 6)
    exact = trajectory_cost(trace, world, weights)
    # the real trace (no collision): only the soft minimum differs, by < tau log(T)
    assert float(smooth_cost(trace, world, weights, 1e-6)) == pytest.approx(
        float(exact.total), rel=1e-6
    )
    # a trace that hits at step 3 of 7: the survival surrogate gives (T - 3) / T
    clearance = jnp.asarray([0.05, 0.04, 0.01, -0.002, -0.01, 0.01, 0.02])
    hit = trace.replace(clearance=clearance)
    exact_hit = trajectory_cost(hit, world, weights)
    assert float(exact_hit.collision) == pytest.approx(float(weights.k_collision) * 4 / 7)
    assert float(smooth_cost(hit, world, weights, 1e-5)) == pytest.approx(
        float(exact_hit.total), rel=1e-4
    )


@pytest.mark.slow
def test_rollout_cost_gradient_matches_finite_differences(small):
    _, world, params, state = small
    weights = default_cost_weights(jnp.float64)

    def cost(field):
        _, trace = predict(params.replace(field=field), state, world, 5)
        return smooth_cost(trace, world, weights, 0.005)

    field = params.field
    grad = jax.jit(jax.grad(cost))(field)
    assert np.all(np.isfinite(np.asarray(grad))) and float(jnp.abs(grad).max()) > 0
    rng = np.random.default_rng(1)
    f = jax.jit(cost)
    for _ in range(3):
        v = jnp.asarray(rng.normal(size=field.shape))
        # central differences: truncation O(h^2); at h = 1e-6 the float64 rounding of the cost
        # (~1e-13 here) already shows as ~1e-4 relative noise once sums are reassociated
        h = 1e-4
        fd = (f(field + h * v) - f(field - h * v)) / (2 * h)
        np.testing.assert_allclose(float(jnp.sum(grad * v)), float(fd), rtol=1e-4, atol=1e-8)


@pytest.mark.slow
def test_refiner_adds_an_agent_that_the_pool_finds_cheaper():
    from icf_jax.agents.pool import Agent, AgentPool, PoolConfig
    from icf_jax.planners.planner import Refiner
    from icf_jax.world.scene import build_world

    sc = load_scenario("static1-compact")
    world = build_world(sc, spacing=0.1)
    pool = AgentPool(world, PoolConfig(capacity=4, horizon=8))
    rng = np.random.default_rng(2)
    base = make_params(world.model, world.obstacles.capacity, "cf-fixed", dt=0.05)
    for i in range(3):
        field = rng.normal(size=base.field.shape)
        field /= np.linalg.norm(field, axis=-1, keepdims=True)
        field[2, 0] = 0.0  # a pair without a field: refinement must keep it without one
        pool.add(Agent(base.replace(field=jnp.asarray(field, base.field.dtype)), f"a{i}"))
    state = initial_state(world.model, sc.q_start)
    ev = pool.evaluate(state)
    best = pool.select(ev)
    refiner = Refiner(3, learning_rate=0.01)
    refiner(pool, state)
    refined = [i for i, a in enumerate(pool.slots) if a is not None and a.label.startswith("ref")]
    # small steps: a near-duplicate of its parent, so it took the parent's slot
    assert len(refined) == refiner.added + refiner.replaced == 1, refiner.gains
    ev2 = pool.evaluate(state)  # evaluated by the pool like any agent: cheaper than its parent
    assert ev2.cost[refined[0]] < ev.cost[best]
    assert refiner.gains[0] == pytest.approx(ev.cost[best] - ev2.cost[refined[0]], rel=1e-3)
    norms = np.linalg.norm(np.asarray(pool.slots[refined[0]].params.field), axis=-1)
    assert norms[2, 0] == 0.0  # refined on the unit sphere, zero vectors kept
    np.testing.assert_allclose(np.delete(norms.ravel(), 2 * norms.shape[1]), 1.0, atol=1e-5)
    with pytest.raises(ValueError, match="refinement steps must be >= 1, got 0"):
        Refiner(0)

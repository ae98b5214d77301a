"""STOMP and CHOMP: the shared cost against NumPy/MuJoCo references, gradients against finite
differences, and plans verified by the independent MuJoCo judge."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

from icf_jax.global_planning.validity import SphereValidity
from icf_jax.sim.open_loop import simulate_global
from icf_jax.trajopt.cost import (
    finite_difference_matrix,
    full_path,
    make_problem,
    obstacle_costs,
    smoothness,
    straight_line,
    trajectory_cost,
)
from icf_jax.trajopt.plan import densify, plan_trajopt
from icf_jax.world.mujoco_scene import Judge
from icf_jax.world.primitives import stack_obstacles
from icf_jax.world.scenarios import load_scenario


@pytest.fixture(scope="module")
def static2():
    sc = load_scenario("static2-compact")
    model = sc.robot.model(jnp.float64)
    obstacles = stack_obstacles(sc.obstacles, dtype=jnp.float64)
    problem = make_problem(model, obstacles, sc.q_start, sc.q_goal, num_waypoints=12)
    return sc, problem


def test_smoothness_is_the_finite_difference_quadratic(static2):
    _, problem = static2
    theta = np.random.default_rng(0).normal(size=(12, 7))
    a = finite_difference_matrix(12)
    ends = np.asarray(problem.q_start)[None], np.asarray(problem.q_goal)[None]
    path = np.concatenate([ends[0], theta, ends[1]])
    acc = path[2:] - 2 * path[1:-1] + path[:-2]
    assert_close(smoothness(problem, jnp.asarray(theta)), 0.5 * np.sum(acc**2), 1e-9)
    # A carries the interior part: with zero boundaries the quadratic is 0.5 |A theta|^2
    zero = problem.replace(q_start=problem.q_start * 0, q_goal=problem.q_goal * 0)
    assert_close(smoothness(zero, jnp.asarray(theta)), 0.5 * np.sum((a @ theta) ** 2), 1e-9)


@pytest.mark.slow
def test_obstacle_cost_matches_mujoco_spheres_and_numpy(static2):
    sc, problem = static2
    path = np.asarray(full_path(problem, straight_line(problem)))
    cost, clearance = obstacle_costs(problem, jnp.asarray(path))
    checker = SphereValidity(sc.robot, tuple(sc.obstacles))
    # clearance: NumPy SDF on MuJoCo's sphere centres
    assert_close(clearance, checker.clearance_batch(path), 1e-6)
    # the STOMP cost, transcribed: sum over spheres of max(eps - c, 0) * |d centre / d step|
    centres = np.stack([checker.sphere_centres(q).copy() for q in path])
    from icf_jax.global_planning.validity import primitive_distance

    d = primitive_distance(
        checker.shape, checker.size, checker.pos, checker.rot, centres.reshape(-1, 3)
    ).reshape(len(path), -1, len(sc.obstacles))
    c = d.min(axis=2) - checker.radius[None]
    speed = np.linalg.norm(np.gradient(centres, axis=0), axis=-1)
    expected = np.sum(np.maximum(0.05 - c, 0.0) * speed, axis=1)
    assert expected.max() > 0  # the straight line does pass through the obstacles
    assert_close(cost, expected, 1e-6)


@pytest.mark.slow
def test_cost_gradient_matches_finite_differences(static2):
    _, problem = static2
    theta = straight_line(problem)
    grad = jax.grad(lambda th: trajectory_cost(problem, th))(theta)
    rng = np.random.default_rng(1)
    for _ in range(3):
        v = jnp.asarray(rng.normal(size=theta.shape))
        h = 1e-6
        fd = (trajectory_cost(problem, theta + h * v) - trajectory_cost(problem, theta - h * v)) / (
            2 * h
        )
        assert np.isfinite(float(grad.sum()))
        np.testing.assert_allclose(float(jnp.sum(grad * v)), float(fd), rtol=1e-5, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["stomp", "chomp"])
def test_plan_is_collision_free_by_the_judge(method):
    sc = load_scenario("static2-compact")
    response, info = plan_trajopt(
        sc.robot, tuple(sc.obstacles), sc.q_start, sc.q_goal, method, time_budget=5.0, seed=3
    )
    assert response.status == "solved", response.status
    assert info["iterations"] >= 1 and info["compile_s"] > 0
    path = response.path
    assert_close(path[0], sc.q_start, 1e-6)
    assert_close(path[-1], sc.q_goal, 1e-6)
    judge = Judge(sc.robot, sc.obstacles)
    dense = densify(path, 0.01)
    assert min(judge.clearance(q).distance for q in dense) > 0.0
    # the straight line it started from is not collision-free
    line = densify(np.stack([sc.q_start, sc.q_goal]), 0.01)
    assert min(judge.clearance(q).distance for q in line) < 0.0


def test_plan_rejects_an_invalid_goal():
    sc = load_scenario("static1-compact")
    obstacles = tuple(sc.obstacles)
    judge = Judge(sc.robot, obstacles)
    # a goal configuration whose end effector sits in the obstacle: any q with clearance < 0
    qs = np.linspace(sc.q_start, sc.q_goal, 50)
    q_bad = next(q for q in qs if judge.clearance(q).distance < 0)
    response, _ = plan_trajopt(sc.robot, obstacles, sc.q_start, q_bad, "stomp", time_budget=0.5)
    assert response.status == "invalid goal" and response.path is None
    with pytest.raises(ValueError, match="unknown trajectory optimiser 'chompp'"):
        plan_trajopt(sc.robot, obstacles, sc.q_start, sc.q_goal, "chompp")


@pytest.mark.slow
def test_stomp_executed_open_loop_reaches_the_goal():
    res = simulate_global(load_scenario("static1-compact"), "stomp", time_budget=2.0, seed=0)
    assert res.success, res.reason
    assert res.min_clearance > 0
    assert res.planner["plan_status"] == "solved" and res.iteration_ms_median > 0

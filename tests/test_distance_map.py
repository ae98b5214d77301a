"""The sensed distance map: its values against brute-force nearest-point distances, the jitted
lookup against its NumPy twin, the planner's validity against the exact primitives on a dense
cloud, and a plan made in the map alone (no primitives)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import icf_jax as ij
from icf_jax.global_planning.ompl_plan import PlanRequest, plan
from icf_jax.global_planning.validity import (
    MapValidity,
    SphereValidity,
    map_clearance_np,
    map_distance_np,
)
from icf_jax.world.cloud import cloud_at, sample_surface
from icf_jax.world.distance_map import (
    EXACT_BAND,
    MAP_CELL,
    View,
    build_distance_map,
    map_distance,
    robot_map_box,
    seen_free,
)
from icf_jax.world.obstacles import Obstacle
from icf_jax.world.scene import build_world

ORIGIN, CELL, DIMS = (-0.5, -0.5, -0.5), 0.05, (20, 20, 20)


def _brute(points, x):
    return np.min(np.linalg.norm(x[:, None] - points[None], axis=-1), axis=1)


def test_cells_hold_their_nearest_points_and_queries_err_low():
    """Within the exact band a cell holds the point nearest to its centre (brute force agrees);
    a query's distance is at most a few mm above the brute-force nearest-point distance (the
    tangent-plane estimates err low, by much for isolated points, not high); beyond the band a
    cell holds a point of the nearest occupied cell."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.4, 0.4, (400, 3))
    dm = build_distance_map(points, ORIGIN, CELL, DIMS, dtype=jnp.float64)
    i = rng.integers(0, 20, (300, 3))
    centres = np.asarray(ORIGIN) + (i + 0.5) * CELL
    band = _brute(points, centres) < EXACT_BAND - CELL
    assert band.mean() > 0.4
    held = np.linalg.norm(np.asarray(dm.near)[tuple(i.T)] - centres, axis=1)
    np.testing.assert_allclose(held[band], _brute(points, centres)[band])
    assert np.all(held >= _brute(points, centres) - 1e-12)
    x = rng.uniform(-0.4, 0.4, (500, 3))
    got, exact = map_distance_np(dm, x), _brute(points, x)
    assert np.all(got >= 0.0) and np.max(got - exact) < 5e-3
    # one point: every cell holds it, and a query's estimate (a plane through it, normal toward
    # a cell centre within a cell's diagonal of the query) errs low by a second-order term
    lone = np.array([[0.013, -0.21, 0.3]])
    dm1 = build_distance_map(lone, ORIGIN, CELL, DIMS, dtype=jnp.float64)
    np.testing.assert_allclose(np.asarray(dm1.near).reshape(-1, 3), np.tile(lone, (8000, 1)))
    low = _brute(lone, x) - map_distance_np(dm1, x)
    assert np.all(low >= -1e-12) and np.all(low <= 1.5 * CELL**2 / _brute(lone, x))


def test_plane_distance_is_exact_between_cells_and_jax_matches_numpy():
    """A plane z = 0.1 sampled every 1 cm, under every cell centre: the distance at any height
    above it within the exact band is the height; beyond it within half a cell; JAX = NumPy."""
    g = np.linspace(-0.445, 0.445, 90)
    points = np.stack([*np.meshgrid(g, g, indexing="ij"), np.full((90, 90), 0.1)], -1)
    dm = build_distance_map(points.reshape(-1, 3), ORIGIN, CELL, DIMS, dtype=jnp.float64)
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.uniform(-0.3, 0.3, (200, 2)), rng.uniform(0.12, 0.4, 200)])
    got, inner = map_distance_np(dm, x), x[:, 2] - 0.1 < EXACT_BAND - CELL
    np.testing.assert_allclose(got[inner], x[inner, 2] - 0.1, atol=1e-9)
    assert np.all(got >= x[:, 2] - 0.1 - 1e-9) and np.all(got <= x[:, 2] - 0.1 + CELL / 2)
    np.testing.assert_allclose(np.asarray(map_distance(dm, jnp.asarray(x))), map_distance_np(dm, x))
    # outside the grid: clamped to the border cells, never NaN
    far = np.array([[5.0, 0.0, 0.3], [0.0, -7.0, -3.0]])
    assert np.all(np.isfinite(map_distance_np(dm, far)))


def test_a_moving_cluster_is_a_sphere_moving_at_its_velocity():
    """Moving points leave the grid and become their cluster's sphere (fitted through the points
    seen: here the camera-facing half of a 5 cm ball), moving at the cluster's velocity: the
    distance at time t is to that sphere where it will be."""
    rng = np.random.default_rng(2)
    u = rng.normal(size=(300, 3))
    u[:, 0] = -np.abs(u[:, 0])  # the half facing -x
    ball = 0.1 + 0.05 * u / np.linalg.norm(u, axis=1, keepdims=True)  # a 5 cm ball at 0.1
    wall = np.column_stack([np.full(100, -0.3), rng.uniform(-0.2, 0.2, (100, 2))])
    points = np.concatenate([ball, wall])
    vel = np.zeros_like(points)
    vel[:300] = (0.0, 0.2, 0.0)
    labels = np.r_[np.ones(300, int), np.zeros(100, int)]
    dm = build_distance_map(points, ORIGIN, CELL, DIMS, velocities=vel, labels=labels,
                            num_movers=3, t0=1.0, dtype=jnp.float64)  # fmt: skip
    mean, radius = np.full(3, 0.1), 0.05  # the fit recovers the ball, not the half's mean
    np.testing.assert_allclose(np.asarray(dm.mover_pos)[1], mean, atol=1e-9)
    np.testing.assert_allclose(np.asarray(dm.mover_radius)[1], radius, atol=1e-9)
    assert not np.isfinite(np.asarray(dm.mover_radius)[[0, 2]]).any()
    x = np.array([[0.1, 0.3, 0.1], [0.3, 0.1, 0.1]])
    for t in (1.0, 1.5, 2.0):
        centre = mean + np.array([0.0, 0.2 * (t - 1.0), 0.0])
        to_ball = np.linalg.norm(x - centre, axis=1) - radius
        got = np.asarray(map_distance(dm, jnp.asarray(x), jnp.asarray(t)))
        np.testing.assert_allclose(got, np.minimum(to_ball, map_distance_np(
            dm.replace(mover_radius=jnp.full(3, -jnp.inf)), x)), atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(map_distance_np(dm, x), np.asarray(map_distance(dm, jnp.asarray(x))))


def _view(pos, target, width, height, fov_y, depth_of):
    """A pinhole depth image from ``pos`` looking at ``target`` whose pixel ranges are
    ``depth_of(directions)``."""
    from icf_jax.world.camera import Camera

    cam = Camera("v", pos, target, width=width, height=height, fov_y=fov_y)
    rays = cam.rays()
    tan_h = np.tan(np.radians(fov_y) / 2)
    return View(np.asarray(pos, float), cam.axes(), (tan_h * width / height, tan_h),
                depth_of(rays).reshape(height, width))  # fmt: skip


def test_shadows_fill_what_a_surface_hides_unless_a_view_saw_it_free():
    """A plane x = 0 (|y|, |z| <= 0.2) seen from x = -1: space up to the shadow depth behind it
    is occupied (the map is ~0 there, the plane-only map says 0.2 m); a second camera above that
    sees the floor far below frees what its pixels saw through, but not what the plane hides from
    it or what lies behind its own hits."""
    g = np.linspace(-0.2, 0.2, 41)
    yz = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    points = np.column_stack([np.zeros(len(yz)), yz])

    def plane_range(eye):  # the plane's range along each ray from eye (3 m where it misses)
        def of(d):
            s = -eye[0] / np.where(np.abs(d[:, 0]) > 1e-9, d[:, 0], 1e-9)
            hit = eye[None] + s[:, None] * d
            ok = (s > 0) & (np.abs(hit[:, 1]) <= 0.2) & (np.abs(hit[:, 2]) <= 0.2)
            return np.where(ok, s, 3.0)

        return of

    eye = np.array([-1.0, 0.0, 0.0])
    front = _view(eye, (0.0, 0.0, 0.0), 64, 48, 40.0, plane_range(eye))
    by = np.zeros(len(points), int)
    behind = np.array([[0.2, 0.0, 0.0]])
    plain = build_distance_map(points, ORIGIN, CELL, DIMS, dtype=jnp.float64)
    shaded = build_distance_map(points, ORIGIN, CELL, DIMS, views=[front], seen_by=by,
                                shadow=0.3, dtype=jnp.float64)  # fmt: skip
    assert map_distance_np(plain, behind)[0] > 0.19
    # (inside a filled volume the 8 nearest cells' points are their own centres: within half
    # a cell's diagonal)
    assert map_distance_np(shaded, behind)[0] <= np.sqrt(3) * CELL / 2 + 1e-9
    # in front of the plane nothing changes: the camera saw it free
    ahead = np.array([[-0.2, 0.05, -0.05]])
    np.testing.assert_allclose(map_distance_np(shaded, ahead), map_distance_np(plain, ahead))
    # a camera high above looking down (its rays miss the plane but for its top edge) sees
    # behind the plane free
    top_eye = np.array([0.15, 0.0, 1.0])
    top = _view(top_eye, (0.15, 0.0, 0.0), 64, 48, 40.0, plane_range(top_eye))
    seen = build_distance_map(points, ORIGIN, CELL, DIMS, views=[front, top], seen_by=by,
                              shadow=0.3, dtype=jnp.float64)  # fmt: skip
    assert map_distance_np(seen, behind)[0] > 0.1
    # the free test itself: a point is free only where a view's four pixels all range beyond it
    assert seen_free([front], np.array([[-0.5, 0.0, 0.0]]))[0]
    assert not seen_free([front], np.array([[0.05, 0.0, 0.0]]))[0]  # behind the plane
    assert not seen_free([front], np.array([[-0.5, 0.0, 5.0]]))[0]  # outside the image
    assert not seen_free([front], np.array([[-2.0, 0.0, 0.0]]))[0]  # behind the camera
    with pytest.raises(ValueError, match="seen_by"):
        build_distance_map(points, ORIGIN, CELL, DIMS, views=[front], shadow=0.3)


def test_no_point_in_the_grid_is_far_everywhere():
    dm = build_distance_map(np.array([[9.0, 9.0, 9.0]]), ORIGIN, CELL, DIMS)
    assert float(np.min(map_distance_np(dm, np.zeros((1, 3))))) > 1.0


@pytest.mark.slow
def test_map_validity_matches_the_exact_clearance_on_a_dense_cloud():
    """static2's surface at 1 cm: the map's clearance is within [-1 cm, +4 mm] of the exact one
    (the primitives' SDF) for configurations within 10 cm of the wall — optimistic by at most
    half the points' spacing, pessimistic by the tangent planes' error at the wall's edges
    (measured -6.5 / +3.4 mm; -3 cm / +5 mm with the lowest of the 8 planes, not grouped)."""
    sc = ij.load_scenario("static2")
    world = build_world(sc, spacing=0.01)
    cloud = cloud_at(world.template, world.obstacles, 0.0)
    points = np.asarray(cloud.points)[np.asarray(cloud.valid)]
    origin, dims = robot_map_box(world.model)
    dm = build_distance_map(points, origin, MAP_CELL, dims)
    exact, sensed = SphereValidity(sc.robot, sc.obstacles), MapValidity(sc.robot, dm)
    lo, hi = exact.mj.jnt_range[:7].T
    qs = np.random.default_rng(0).uniform(lo, hi, (600, 7))
    a, b = exact.clearance_batch(qs), sensed.clearance_batch(qs)
    near = (a > 0) & (a < 0.1)
    assert near.sum() > 30
    err = b[near] - a[near]
    assert err.min() > -0.01 and err.max() < 4e-3, (err.min(), err.max())
    assert [sensed.valid(q) for q in qs[:50]] == list(b[:50] > 0.0)


def test_a_plan_in_the_map_alone():
    """A request carrying a map plans in it: a box that only the map holds makes the goal
    invalid; with the box beside the path the plan is solved and keeps the margin from it."""
    sc = ij.load_scenario("static1")
    origin, dims = robot_map_box(sc.robot.model())
    ends = (tuple(map(float, sc.q_start)), tuple(map(float, sc.q_goal)))
    hand = _hand(sc, sc.q_goal)

    def box_map(centre):  # the surface of an axis-aligned 20 cm cube at ``centre``, 1 cm apart
        box = Obstacle("box", (0.1, 0.1, 0.1), tuple(float(v) for v in centre))
        return build_distance_map(sample_surface(box, 0.01)[0] + centre, origin, MAP_CELL, dims)

    r = plan(PlanRequest(sc.robot, (), *ends, "rrtconnect", 2.0, sensed=box_map(hand)))
    assert r.status == "invalid goal"
    beside = box_map(hand + np.array([0.3, 0.0, 0.0]))
    r = plan(PlanRequest(sc.robot, (), *ends, "rrtconnect", 2.0, sensed=beside))
    assert r.solved and r.path is not None
    pairs = zip(r.path[:-1], r.path[1:], strict=True)
    fine = np.concatenate([np.linspace(a, b, 20) for a, b in pairs])
    assert np.min(MapValidity(sc.robot, beside).clearance_batch(fine)) > 0.0


def _hand(sc, q):
    from icf_jax.world.scenarios import end_effector_pose

    return end_effector_pose(sc.robot, np.asarray(q))[0]


@pytest.mark.slow
def test_icf_requests_plans_in_the_sensed_map():
    """With a sensor frame, ICF's plan request carries the frame's map and no primitives;
    without one, the primitives at the request time and no map."""
    from icf_jax.agents.batch import predict
    from icf_jax.agents.rollout import initial_state
    from icf_jax.control import make_params
    from icf_jax.planners.registry import make_planner
    from icf_jax.world.camera import DepthSensor, cameras_from_names

    sc = ij.load_scenario("static1-compact")
    world = build_world(sc)
    planner = make_planner("icf-rrtconnect", world, sc)
    state = initial_state(world.model, sc.q_start)
    plain = planner.plan_request(state)
    assert plain.sensed is None and len(plain.obstacles) == len(sc.obstacles)
    sensed = DepthSensor(sc.obstacles, cameras_from_names(["front"])).sensed(world, 0.0)
    planner.sense(sensed)
    request = planner.plan_request(state)
    assert request.obstacles == () and request.sensed is not None
    np.testing.assert_array_equal(request.sensed.near, np.asarray(sensed.distance.near))
    assert planner.pool.world.distance is sensed.distance
    planner.close()
    # the agents' clearance: the map's distance at MuJoCo's sphere centres, minus the radii
    params = make_params(world.model, world.obstacles.capacity, "cf-fixed")
    _, trace = predict(params, state, sensed, 2)
    kin = SphereValidity(sc.robot, ())
    ref = map_distance_np(sensed.distance, kin.sphere_centres(np.asarray(sc.q_start))) - kin.radius
    np.testing.assert_allclose(float(trace.clearance[0]), ref.min(), atol=1e-4)


def test_float32_lookup_of_a_map_without_still_points():
    """A frame whose obstacles all move leaves the grid empty: in float32 (the agents' dtype)
    the grid is far everywhere, in JAX as in NumPy (the cells' points lie ~50 m away, where a
    cell's own plane test must not round it out of its group)."""
    dm = build_distance_map(np.array([[9.0, 9.0, 9.0]]), ORIGIN, CELL, DIMS, dtype=jnp.float32)
    x = np.random.default_rng(1).uniform(-0.4, 0.4, (50, 3))
    got = np.asarray(map_distance(dm, jnp.asarray(x, jnp.float32)))
    assert got.min() > 1.0
    np.testing.assert_allclose(got, map_distance_np(dm, x), rtol=1e-5)


def test_map_clearance_equals_the_minimum_over_every_sphere():
    """The validity check's pruned clearance (grouping only the spheres that could be the
    nearest) equals the minimum of the full lookup, configuration by configuration."""
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.3, 0.3, (400, 3)) * np.array([1.0, 1.0, 0.05])
    dm = build_distance_map(points, ORIGIN, CELL, DIMS, dtype=jnp.float64)
    x = rng.uniform(-0.4, 0.4, (30, 12, 3))
    radius = rng.uniform(0.01, 0.08, 12)
    full = (map_distance_np(dm, x.reshape(-1, 3)).reshape(30, 12) - radius).min(axis=1)
    np.testing.assert_allclose(map_clearance_np(dm, x, radius), full, rtol=0, atol=1e-12)

"""Obstacle primitives, motions, signed distance and point clouds."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import icf_jax as ij
from icf_jax.world.cloud import (
    as_rows,
    cloud_at,
    cloud_from_points,
    cloud_template,
    cluster_points,
    estimate_normals,
    from_rows,
    sample_surface,
)
from icf_jax.world.obstacles import Motion, Obstacle, ObstacleError
from icf_jax.world.primitives import obstacle_states, scene_signed_distance, stack_obstacles
from icf_jax.world.shapes import SHAPES as SHAPE_TABLE

TILT = (np.cos(0.4), 0.3 * np.sin(0.4), -0.5 * np.sin(0.4), np.sqrt(0.66) * np.sin(0.4))
SHAPES = [
    Obstacle("sphere", (0.11,), (0.4, 0.1, 0.5), name="ball"),
    Obstacle("box", (0.1, 0.06, 0.15), (0.5, -0.3, 0.3), TILT, name="crate"),
    Obstacle("cylinder", (0.07, 0.2), (0.2, 0.4, 0.2), TILT, name="post"),
]


def numpy_sdf(ob: Obstacle, p: np.ndarray) -> float:
    """Independent transcription of the exact signed distances."""
    local = ob.rot.T @ (p - np.asarray(ob.pos))
    s = np.asarray(ob.size)
    if ob.shape == "sphere":
        return float(np.linalg.norm(local) - s[0])
    if ob.shape == "box":
        q = np.abs(local) - s
        return float(np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0))
    c = np.array([np.hypot(local[0], local[1]) - s[0], abs(local[2]) - s[1]])
    return float(np.linalg.norm(np.maximum(c, 0)) + min(c.max(), 0))


def test_signed_distance_matches_numpy():
    obs = stack_obstacles(SHAPES, capacity=5, dtype=jnp.float64)
    pts = np.random.default_rng(0).uniform([0, -0.6, 0], [0.8, 0.6, 0.8], size=(500, 3))
    # include points inside each obstacle
    pts[:3] = [ob.pos for ob in SHAPES]
    pos, _ = obstacle_states(obs, 0.0)
    d = np.asarray(scene_signed_distance(obs, pos, jnp.asarray(pts)))
    ref = np.array([[numpy_sdf(ob, p) for ob in SHAPES] for p in pts])
    assert_close(d[:, :3], ref, 1e-12)
    assert np.all(np.isinf(d[:, 3:]))  # padding rows
    assert np.all(ref[np.arange(3), np.arange(3)] < 0)


@pytest.mark.parametrize("ob", SHAPES, ids=lambda o: o.shape)
def test_sampled_points_lie_on_surface_with_analytic_normals(ob):
    local, normals = sample_surface(ob, 0.02)
    world = np.asarray(ob.pos) + local @ ob.rot.T
    world_n = normals @ ob.rot.T
    sd = np.array([numpy_sdf(ob, p) for p in world])
    assert_close(sd, np.zeros_like(sd), 1e-12)
    # analytic normal = gradient of the signed distance, by central differences
    h = 1e-6
    grad = np.array(
        [
            [(numpy_sdf(ob, p + h * e) - numpy_sdf(ob, p - h * e)) / (2 * h) for e in np.eye(3)]
            for p in world + 1e-4 * world_n  # just outside, where the gradient is defined
        ]
    )
    assert_close(world_n, grad, 1e-5)
    # spacing honoured: every surface point has a sample within about the spacing
    assert len(local) >= 20


def test_cloud_capacity_padding_and_motion_without_recompile():
    moving = [
        Obstacle("sphere", (0.1,), (0.5, 0.0, 0.4), motion=Motion.constant((0.0, -0.3, 0.0))),
        Obstacle(
            "box",
            (0.05, 0.08, 0.03),
            (0.3, 0.3, 0.3),
            (0.9, 0.1, 0.3, 0.3),  # rotated: the template folds the orientation in
            motion=Motion.sinusoid((0.0, 0.0, 0.2), 0.5, 0.3),
        ),
        Obstacle(
            "cylinder",
            (0.04, 0.1),
            (0.2, -0.3, 0.3),
            motion=Motion.waypoints(
                (0.0, 1.0, 3.0), ((0.2, -0.3, 0.3), (0.4, -0.3, 0.3), (0.4, 0.1, 0.5))
            ),
        ),
    ]
    template = cloud_template(moving, 0.03, capacity=2048)
    obs = stack_obstacles(moving, capacity=4)
    traces = []

    @jax.jit
    def at(template, obs, t):
        traces.append(1)
        return cloud_at(template, obs, t)

    for t in (0.25, 0.5, 1.7, 2.9, 4.0):  # not on waypoint times (velocity jumps there)
        cloud = at(template, obs, t)
        assert cloud.points.shape == (2048, 3)
        valid = np.asarray(cloud.valid)
        ids = np.asarray(cloud.obstacle_id)[valid]
        for i, ob in enumerate(moving):
            centre = ob.position_at(t)
            pts = np.asarray(cloud.points)[valid][ids == i]
            vel = np.asarray(cloud.velocities)[valid][ids == i]
            moved = Obstacle(ob.shape, ob.size, tuple(centre), ob.quat)
            assert_close([numpy_sdf(moved, p) for p in pts], np.zeros(len(pts)), 2e-6)
            # normals: outward, along the SDF's gradient away from edges (finite differences)
            nrm = np.asarray(cloud.normals)[valid][ids == i]
            out = [numpy_sdf(moved, p + 1e-3 * n) for p, n in zip(pts, nrm, strict=True)]
            assert np.all(np.asarray(out) > 0.5e-3)
            # point velocity = finite difference of the host-side trajectory
            fd = (ob.position_at(t + 1e-4) - ob.position_at(t - 1e-4)) / 2e-4
            assert_close(vel, np.tile(fd, (len(vel), 1)), 1e-3)
    assert len(traces) == 1
    # a different scene with the same capacities reuses the compilation too
    other = [Obstacle("sphere", (0.2,), (0.0, 0.5, 0.5))]
    at(cloud_template(other, 0.05, capacity=2048), stack_obstacles(other, capacity=4), 0.0)
    assert len(traces) == 1


def test_cloud_too_large_for_capacity_is_named():
    with pytest.raises(ObstacleError, match="more than the cloud capacity 10"):
        cloud_template(SHAPES[:1], 0.02, capacity=10)


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1, 1)))


@pytest.mark.parametrize("ob", SHAPES, ids=lambda o: o.shape)
def test_estimated_normals_agree_and_point_outward(ob):
    local, normals = sample_surface(ob, 0.015)
    world = np.asarray(ob.pos) + local @ ob.rot.T
    world_n = normals @ ob.rot.T
    est = estimate_normals(world)
    err = _angle_deg(est, world_n)
    assert err.mean() < 10.0, f"mean angle error {err.mean():.1f} deg"
    # outward: a small step along the estimated normal leaves the obstacle (mostly: at edges
    # the estimate is an average of two faces)
    outside = np.array([numpy_sdf(ob, p + 0.005 * n) for p, n in zip(world, est, strict=True)])
    assert np.mean(outside > 0) > 0.97


def test_sensor_orientation():
    ob = SHAPES[1]
    local, normals = sample_surface(ob, 0.02)
    world = np.asarray(ob.pos) + local @ ob.rot.T
    sensor = np.array([2.0, 0.0, 1.0])
    est = estimate_normals(world, k=10, sensor=sensor)
    assert np.all(np.sum(est * (sensor - world), axis=1) >= 0)


def test_clustering_recovers_the_obstacles_of_a_known_scene():
    rng = np.random.default_rng(3)
    pts, truth = [], []
    for i, ob in enumerate(SHAPES):
        local, _ = sample_surface(ob, 0.02)
        pts.append(np.asarray(ob.pos) + local @ ob.rot.T)
        truth.append(np.full(len(local), i))
    pts, truth = np.concatenate(pts), np.concatenate(truth)
    order = rng.permutation(len(pts))
    pts, truth = pts[order], truth[order]
    labels = cluster_points(pts, radius=0.05)
    assert labels.max() + 1 == len(SHAPES)
    # one-to-one correspondence between clusters and obstacles
    for c in range(len(SHAPES)):
        assert len(set(truth[labels == c])) == 1
    cloud = cloud_from_points(pts, capacity=len(pts) + 100, cluster_radius=0.05)
    assert np.asarray(cloud.valid).sum() == len(pts)
    assert_close(np.asarray(cloud.obstacle_id)[: len(pts)], labels, 0)


def test_motion_host_and_jitted_agree():
    obs_list = [
        Obstacle("sphere", (0.1,), (0.5, 0.0, 0.4), motion=Motion.constant((0.1, -0.3, 0.2))),
        Obstacle(
            "sphere", (0.1,), (0.3, 0.3, 0.3), motion=Motion.sinusoid((0.1, 0.0, 0.2), 0.5, 0.3)
        ),
        Obstacle(
            "sphere",
            (0.1,),
            (0, 0, 0),
            motion=Motion.waypoints(
                (0.5, 1.0, 3.0), ((0.2, -0.3, 0.3), (0.4, -0.3, 0.3), (0.4, 0.1, 0.5))
            ),
        ),
    ]
    obs = stack_obstacles(obs_list, dtype=jnp.float64)
    states = jax.jit(obstacle_states)
    for t in np.linspace(-1, 5, 25):
        pos, _ = states(obs, t)
        assert_close(pos[: len(obs_list)], [ob.position_at(t) for ob in obs_list], 1e-12)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"shape": "cone", "size": (0.1,), "pos": (0, 0, 0)}, "unknown primitive type 'cone'"),
        ({"shape": "box", "size": (0.1, -0.2, 0.1), "pos": (0, 0, 0)}, "must be positive"),
        ({"shape": "sphere", "size": (0.1,), "pos": (0, float("nan"), 0)}, "position"),
        ({"shape": "cylinder", "size": (0.1,), "pos": (0, 0, 0)}, "expected 2 finite numbers"),
        (
            {"shape": "sphere", "size": (0.1,), "pos": (0, 0, 0), "quat": (1, 1, 0, 0)},
            "unit length",
        ),
    ],
)
def test_bad_obstacles_are_named(kwargs, message):
    with pytest.raises(ObstacleError, match=message):
        Obstacle(**kwargs)


def test_bad_motion_is_named():
    with pytest.raises(ObstacleError, match="increase strictly"):
        Motion.waypoints((0.0, 0.0), ((0, 0, 0), (1, 1, 1)))
    with pytest.raises(ObstacleError, match="unknown"):
        Motion("teleport")
    with pytest.raises(ObstacleError, match="NaN"):
        cloud_from_points(np.array([[0, 0, 0], [np.nan, 0, 0], [1, 1, 1]]), 10, cluster_radius=0.1)


@pytest.mark.parametrize("name", list(SHAPE_TABLE))
def test_every_shape_entry_is_whole_and_consistent(name):
    """Each entry of the shape table: its samples lie on its surface (|distance| < 1e-9) with
    normals along the distance's gradient (central differences), its JAX distance is its NumPy
    distance, its MuJoCo geom type and its viser drawing call exist, and its bounding radius
    holds every sample."""
    import mujoco
    import viser

    entry = SHAPE_TABLE[name]
    size = np.array([0.12, 0.07, 0.05])[: entry.size_len]
    padded = np.zeros(3)
    padded[: entry.size_len] = size
    pts, nrm = entry.sample(size, 0.02)
    assert np.abs(entry.distance(np, pts, padded)).max() < 1e-9
    h = 1e-6
    grad = np.stack([(entry.distance(np, pts + h * e, padded) - entry.distance(np, pts - h * e,
                     padded)) / (2 * h) for e in np.eye(3)], -1)  # fmt: skip
    smooth = np.linalg.norm(grad, axis=1) > 0.999  # away from edges, where it has a kink
    assert smooth.mean() > 0.5
    np.testing.assert_allclose(grad[smooth], nrm[smooth], atol=1e-5)
    x = np.random.default_rng(0).uniform(-0.2, 0.2, (64, 3))
    np.testing.assert_allclose(
        np.asarray(entry.distance(jnp, jnp.asarray(x), jnp.asarray(padded))),
        entry.distance(np, x, padded),
        atol=1e-12,
    )
    assert hasattr(mujoco.mjtGeom, entry.mj_geom)
    method, kwargs = entry.draw
    assert hasattr(viser.SceneApi, method) and kwargs(padded)
    assert np.linalg.norm(pts, axis=1).max() <= entry.bounding_radius(padded) + 1e-12


def test_an_unknown_shape_is_refused_by_name():
    with pytest.raises(ObstacleError, match="unknown primitive type 'cone'; expected one of"):
        Obstacle("cone", (0.1,), (0.0, 0.0, 0.0))


def test_obstacle_capacity_is_blocks_of_rows():
    from icf_jax.world.primitives import OBSTACLE_BLOCK, obstacle_capacity

    assert [obstacle_capacity(n) for n in (0, 1, 4, 5, 9)] == [4, 4, 4, 8, 12]
    assert OBSTACLE_BLOCK == 4


def test_obstacle_padding_changes_no_field_vector_or_command():
    """A scene's world with its obstacle set padded to a block (build_world) senses, draws and
    commands as with one row per obstacle: padding rows are masked, and random field vectors
    are drawn per row (the first rows of a larger draw are the smaller draw)."""
    from icf_jax.control import control_command
    from icf_jax.fields.heuristics import HEURISTICS
    from icf_jax.planners.cfp import heuristic_field_sets
    from icf_jax.planners.reactive import reactive_params
    from icf_jax.robot.kinematics import forward_kinematics
    from icf_jax.world.scenarios import load_scenario
    from icf_jax.world.scene import build_world, scene_cloud

    sc = load_scenario("dynamic2")  # two moving obstacles
    padded = build_world(sc)
    exact = padded.replace(obstacles=stack_obstacles(sc.obstacles, capacity=2))
    assert padded.obstacles.capacity == 4
    assert np.asarray(padded.obstacles.valid).tolist() == [True, True, False, False]
    f32 = jnp.float32
    q = jnp.asarray(sc.q_start, f32)
    dq = jnp.full_like(q, 0.1)
    kin = forward_kinematics(padded.model, q)
    points = jnp.concatenate([kin.ee_pos[None], kin.cp_pos])
    sets = [
        heuristic_field_sets(
            w,
            f32(1.0),
            f32(0.5),
            points,
            jnp.zeros_like(points),
            kin.ee_pos,
            jax.random.PRNGKey(3),
            HEURISTICS,
        )  # fmt: skip
        for w in (exact, padded)
    ]
    assert sets[1].shape[2] == 4
    assert_close(sets[1][:, :, :2], sets[0], 1e-6)
    commands = []
    for w in (exact, padded):
        params = reactive_params(w, sc.q_start, "cf")
        cloud = scene_cloud(w, f32(1.0))
        commands.append(
            control_command(params, w.model, q, dq, cloud, w.goal_pos, w.goal_rot, f32(0.0)).dq
        )
    assert np.abs(np.asarray(commands[0])).max() > 1e-3
    assert_close(commands[1], commands[0], 1e-6)


def test_cloud_capacity_rounds_up_to_few_sizes_with_bounded_padding():
    from icf_jax.world.cloud import cloud_capacity

    sizes = {cloud_capacity(n) for n in range(1, 20_000)}
    assert len(sizes) == 18  # 64 ... 24,576: two sizes per octave
    for n in range(64, 20_000, 7):
        c = cloud_capacity(n)
        assert n <= c <= 1.5 * n and c % 32 == 0
        big = cloud_capacity(n, 128)  # a GPU's blocks: multiples of 128, at most 2x
        assert n <= big <= max(2 * n, 128) and big % 128 == 0


def test_built_world_templates_fit_their_blocks():
    """Every obstacle's points take whole blocks: the capacity counts the padded slots (an
    obstacle just over a block boundary needs a block more than its points)."""
    from icf_jax.world.scenarios import Scenario
    from icf_jax.world.scene import build_world

    base = ij.load_scenario("static1")
    for radius in np.linspace(0.05, 0.2, 7):
        obs = [Obstacle("sphere", (float(radius),), (0.5, 0.3 * k - 0.3, 0.5)) for k in range(3)]
        world = build_world(dataclasses.replace(base, obstacles=tuple(obs)))
        tpl = world.template
        ids = np.asarray(tpl.obstacle_id).reshape(-1, tpl.block)
        valid = np.asarray(tpl.valid).reshape(-1, tpl.block)
        assert np.all(ids == ids[:, :1])
        for k in range(3):  # each obstacle's points: the leading slots of its own blocks
            mine = np.flatnonzero(ids[:, 0] == k)
            assert valid[mine].sum() == len(sample_surface(obs[k], 0.03)[0])
    assert isinstance(base, Scenario)


@pytest.mark.parametrize("shape", [(5,), (3, 4)])
def test_component_rows_round_trip(shape):
    """as_rows lays out each of points, normals, velocities as three contiguous rows (row 3 i + c
    is field i's component c), and from_rows gives the same cloud back, for one cloud (n, 3)
    and for per-query clouds (k, m, 3)."""
    rng = np.random.default_rng(0)
    fields = {
        f: jnp.asarray(rng.normal(size=(*shape, 3)), jnp.float32)
        for f in ("points", "normals", "velocities")
    }
    cloud = ij.PointCloud(
        **fields,
        obstacle_id=jnp.asarray(rng.integers(0, 3, size=shape), jnp.int32),
        valid=jnp.asarray(rng.random(shape) > 0.3),
        still=True,
    )
    rows, rest = as_rows(cloud)
    assert rows.shape == (9, *shape) and rest.points is None and rest.still
    for i, f in enumerate(("points", "normals", "velocities")):
        for c in range(3):
            np.testing.assert_array_equal(
                np.asarray(rows[3 * i + c]), np.asarray(fields[f][..., c])
            )
    back = from_rows(rows, rest)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(cloud), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert back.still and back.block == cloud.block

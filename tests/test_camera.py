"""Simulated depth cameras: MuJoCo ray hits on the true surfaces, occlusion, estimated normals
against MuJoCo's, ids that persist across frames, and runs that sense only what they see."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import icf_jax as ij
from icf_jax.world.camera import (
    CAMERA_PRESETS,
    Camera,
    DepthSensor,
    cameras_from_names,
)
from icf_jax.world.distance_map import map_distance
from icf_jax.world.obstacles import Motion, Obstacle, ObstacleError
from icf_jax.world.primitives import scene_signed_distance as sdf
from icf_jax.world.primitives import stack_obstacles

EYE = Camera("eye", (1.5, 0.0, 0.5), (0.0, 0.0, 0.5), width=48, height=36, noise=0.0)


def _distance_to_surfaces(obstacles, points, t=0.0):
    obs = stack_obstacles(obstacles, capacity=len(obstacles))
    pos = jnp.asarray(np.stack([ob.position_at(t) for ob in obstacles]))
    return np.asarray(sdf(obs, pos, jnp.asarray(points)))  # (n, obstacles)


def test_noise_free_hits_lie_on_the_surfaces_and_occlusion_hides():
    """Every noise-free hit is on a true surface (|SDF| ~ 0 by our exact primitive SDF, an
    implementation independent of MuJoCo's ray casting); a ball behind a wall is not seen,
    and is seen once the wall is gone."""
    wall = Obstacle("box", (0.02, 0.4, 0.4), (0.6, 0.0, 0.5), name="wall")
    ball = Obstacle("sphere", (0.1,), (0.2, 0.0, 0.5), name="ball")  # behind the wall
    side = Obstacle("sphere", (0.08,), (0.3, 0.6, 0.5), name="side")  # beside it, in view
    f = DepthSensor((wall, ball, side), (EYE,)).frame(0.0)
    d = _distance_to_surfaces((wall, ball, side), f.points)
    assert len(f.points) > 100 and np.max(np.abs(d.min(axis=1))) < 1e-5
    assert set(np.unique(f.obstacle)) == {0, 2}  # the ball is hidden
    seen = DepthSensor((ball, side), (EYE,)).frame(0.0)
    assert set(np.unique(seen.obstacle)) == {0, 1}
    # hits are on the side facing the camera, each the obstacle the ray hit
    np.testing.assert_allclose(d[np.arange(len(d)), f.obstacle], 0.0, atol=1e-5)


def test_range_noise_has_the_camera_std():
    ball = Obstacle("box", (0.02, 0.5, 0.5), (0.3, 0.0, 0.5))
    cam = Camera("n", (1.5, 0.0, 0.5), (0.0, 0.0, 0.5), width=64, height=48, noise=0.01)
    f = DepthSensor((ball,), (cam,), seed=3).frame(0.0)
    d = _distance_to_surfaces((ball,), f.points)[:, 0]
    # along the ray; the wall faces the camera, so the SDF is the range error (times cos)
    ray = f.points - np.asarray(cam.pos)
    cos = np.abs(ray[:, 0]) / np.linalg.norm(ray, axis=1)
    assert 0.008 < np.std(d / cos) < 0.012


def test_estimated_normals_match_mujoco_and_face_the_cameras():
    sc = ij.load_scenario("complex-compact")
    cams = cameras_from_names(["front", "left"])
    sensor = DepthSensor(sc.obstacles, cams, max_obstacles=len(sc.obstacles))
    cloud = sensor.cloud(0.0)
    f = sensor.frame(0.0)  # the same scene again (noise differs, normals barely)
    n = int(np.asarray(cloud.valid).sum())
    assert n == len(f.points) > 200
    est = np.asarray(cloud.normals)[:n]
    cos = np.sum(est * f.true_normals, axis=1)
    assert np.median(cos) > 0.98 and np.mean(cos > 0.8) > 0.8
    to_camera = np.asarray([c.pos for c in cams])[f.camera] - np.asarray(cloud.points)[:n]
    assert np.all(np.sum(est * to_camera, axis=1) > -1e-6)  # edge-on views: perpendicular


def test_cluster_ids_persist_across_frames_and_velocities_are_the_motion():
    """Two balls, one moving: each keeps its cluster id frame after frame (association by
    centroid), whatever order clustering finds them in; points carry their ball's velocity."""
    still = Obstacle("sphere", (0.1,), (0.3, 0.35, 0.5), name="still")
    moving = Obstacle(
        "sphere", (0.1,), (0.3, -0.35, 0.5), motion=Motion("constant", (0.0, 0.2, 0.0))
    )
    sensor = DepthSensor((moving, still), (EYE,), max_obstacles=4)
    ids = {}
    for t in (0.0, 0.2, 0.4, 0.6):
        cloud = sensor.cloud(t)
        f = sensor.frame(t)  # same poses: tells which ball each point is on
        cloud_ids = np.asarray(cloud.obstacle_id)[: len(f.points)]
        vel = np.asarray(cloud.velocities)[: len(f.points)]
        for k, ob in enumerate((moving, still)):
            on = f.obstacle == k
            assert len(set(cloud_ids[on])) == 1
            ids.setdefault(k, set()).add(int(cloud_ids[on][0]))
            np.testing.assert_allclose(vel[on], np.broadcast_to(ob.motion.velocity, (on.sum(), 3)))
    assert all(len(v) == 1 for v in ids.values()) and ids[0] != ids[1]


def test_moving_box_and_ball_become_a_box_and_a_sphere_in_the_map():
    """What two cameras see of moving bodies: a box becomes an axis-aligned box whose seen faces
    are the box's (within the points' noise and spacing) and whose hidden sides hold its
    shadows, so it contains the box and is smaller than the sphere about it; a ball its sphere.
    The map is then nowhere optimistic by more than 5 mm near them, and exact beside the box's
    seen face."""
    box = Obstacle(
        "box", (0.05, 0.08, 0.08), (0.6, -0.3, 0.3), motion=Motion.constant((-0.1, 0, 0))
    )
    ball = Obstacle("sphere", (0.08,), (0.45, 0.3, 0.4), motion=Motion.constant((0, -0.2, 0)))
    cams = cameras_from_names(["front", "left"])
    world = ij.build_world(ij.load_scenario("dynamic2"))
    t = 0.5
    dm = DepthSensor((box, ball), cams, max_obstacles=4).sensed(world, t).distance
    centre, half = np.asarray(dm.mover_pos, float), np.asarray(dm.mover_half, float)
    radius = np.asarray(dm.mover_radius, float)
    assert np.isfinite(radius).sum() == 2
    (k,) = np.flatnonzero(radius == 0.0)  # the box
    (j,) = np.flatnonzero(radius > 0.0)  # the ball
    lo, hi = centre[k] - half[k], centre[k] + half[k]
    true_lo, true_hi = box.position_at(t) - box.size, box.position_at(t) + box.size
    np.testing.assert_allclose(hi, true_hi, atol=0.012)  # +x, +y and the top: seen
    assert np.all(lo <= true_lo + 0.005)
    assert np.prod(2 * half[k]) < 4 / 3 * np.pi * np.linalg.norm(box.size) ** 3
    assert abs(radius[j] - 0.08) < 0.01 and np.all(half[j] == 0.0)
    np.testing.assert_allclose(centre[j], ball.position_at(t), atol=0.01)
    x = np.random.default_rng(0).uniform((0.2, -0.6, 0.1), (0.9, 0.6, 0.7), (600, 3))
    truth = _distance_to_surfaces((box, ball), x, t).min(axis=1)
    got = np.asarray(map_distance(dm, jnp.asarray(x, dm.near.dtype), jnp.asarray(t)))
    near = truth < 0.15
    assert near.sum() > 30 and (got - truth)[near].max() < 0.005
    beside = np.column_stack([np.full(20, true_hi[0] + 0.04), np.linspace(-0.36, -0.24, 20),
                              np.full(20, 0.3)])  # fmt: skip
    got = np.asarray(map_distance(dm, jnp.asarray(beside, dm.near.dtype), jnp.asarray(t)))
    np.testing.assert_allclose(got, 0.04, atol=0.008)


def test_bad_cameras_name_the_field():
    with pytest.raises(ObstacleError, match="fov_y = 200"):
        Camera("c", (1, 0, 0), (0, 0, 0), fov_y=200)
    with pytest.raises(ObstacleError, match="target equals pos"):
        Camera("c", (1, 0, 0), (1, 0, 0))
    with pytest.raises(ObstacleError, match="unknown cameras \\['nose'\\]"):
        cameras_from_names(["front", "nose"])
    assert set(CAMERA_PRESETS) >= {"front", "left", "right", "top"}
    with pytest.raises(ObstacleError, match="voxel = -0.01"):
        DepthSensor((), cameras_from_names(["front"]), voxel=-0.01)


@pytest.mark.slow
def test_cfp_runs_on_what_the_cameras_see():
    """CFP in static1 with two cameras: reaches the goal; its agents and the robot sensed the
    camera frames (the cloud in use is the last frame's), and frames never recompile the step."""
    from icf_jax.planners.registry import make_planner
    from icf_jax.sim import simulate as sim
    from icf_jax.world.scene import build_world

    sc = ij.load_scenario("static1-compact")
    world = build_world(sc)
    planner = make_planner("cfp", world, sc)
    sensor = DepthSensor(sc.obstacles, cameras_from_names(["front", "left"]), max_obstacles=1)
    before = sim._jit_step._cache_size()  # other tests of this process compiled other worlds
    res = sim.simulate(sc, planner=planner, world=world, sensor=sensor)
    assert res.success, res.summary()
    agents_cloud = planner.pool.world.cloud
    assert agents_cloud is not None and agents_cloud.points.shape[0] == sensor.capacity
    visible = int(np.asarray(agents_cloud.valid).sum())
    assert 0 < visible < sensor.capacity  # what two cameras see of the ball, not its surface
    assert sim._jit_step._cache_size() - before <= 1  # one compilation for every frame

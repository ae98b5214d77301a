"""Global pre-planning: Algorithms 1 and 2 on hand-made paths, the validity checker, the worker."""

from __future__ import annotations

import os
import signal
import time

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import icf_jax as ij
from icf_jax.global_planning.extraction import (
    algorithm1,
    algorithm2,
    extract_field_vectors,
    obstacle_distances,
)
from icf_jax.global_planning.ompl_plan import RESOLUTION, PlanRequest, plan, resample
from icf_jax.global_planning.validity import SphereValidity, primitive_distance
from icf_jax.global_planning.worker import PlannerWorker
from icf_jax.world.cloud import cloud_at, cloud_template


def _cloud(obstacles, spacing=0.004):
    obs = ij.stack_obstacles(obstacles, capacity=len(obstacles) + 1)  # one empty obstacle slot
    return cloud_at(cloud_template(obstacles, spacing, 32768), obs, 0.0)


SPHERE = [ij.Obstacle("sphere", (0.1,), (0.0, 0.0, 0.0))]
BOX = [ij.Obstacle("box", (0.1, 0.1, 0.1), (0.0, 0.0, 0.0))]


def _run(cloud, x, radius=0.25):
    x = jnp.asarray(x, jnp.float32)
    dist, closest = obstacle_distances(cloud, x, 2)
    b1, v1 = algorithm1(x, dist[:, 0], closest[:, 0])
    b2, v2 = algorithm2(x, dist[:, 0], jnp.float32(radius))
    empty = algorithm1(x, dist[:, 1], closest[:, 1])[1], algorithm2(x, dist[:, 1], radius)[1]
    return np.asarray(b1), bool(v1), np.asarray(b2), bool(v2), empty


def test_detour_over_a_sphere_gives_minus_y():
    theta = np.linspace(np.pi, 0.0, 41)  # from -x over the top to +x
    x = np.stack([0.3 * np.cos(theta), 0 * theta, 0.3 * np.sin(theta)], 1)
    b1, v1, b2, v2, empty = _run(_cloud(SPHERE), x, radius=0.35)
    assert v1 and v2
    assert_close(b1, [0, -1, 0], 1e-2)
    assert_close(b2, [0, -1, 0], 1e-2)
    # the current c = n x b at the top (n = +z) runs along the path (+x)
    assert_close(np.cross([0, 0, 1], b1), [1, 0, 0], 1e-2)
    assert empty == (False, False)  # an obstacle without points has no field vector


def test_detour_around_a_box_side_gives_plus_z():
    theta = np.linspace(np.pi, 0.0, 41)  # from -x around the +y side to +x
    x = np.stack([0.4 * np.cos(theta), 0.3 * np.sin(theta), 0 * theta], 1)
    b1, v1, b2, v2, _ = _run(_cloud(BOX), x, radius=0.35)
    assert v1 and v2
    # a flat face: the closest cloud point may sit half a spacing off the apex (< 3 degrees)
    assert_close(b1, [0, 0, 1], 0.05)
    assert_close(b2, [0, 0, 1], 1e-2)


def test_degenerate_cases():
    # expected directions within 0.05: the closest cloud point (4 mm spacing) is not the exact
    # closest surface point
    cloud = _cloud(SPHERE)
    s = np.linspace(0, 1, 21)[:, None]
    # heading straight at the obstacle (closest step at the end, d_c parallel to v_c)
    head_on = np.array([-0.5, 0, 0]) + s * np.array([0.35, 0, 0])
    _, v1, _, v2, _ = _run(cloud, head_on)
    assert not v1 and not v2
    # the closest step is the last one, beside the obstacle: one-sided difference, defined
    ends_beside = np.array([-0.5, 0.2, 0]) + s * np.array([0.5, 0, 0])
    b1, v1, _, _, _ = _run(cloud, ends_beside)
    assert v1
    assert_close(b1, [0, 0, 1], 0.05)
    # straight past within r: Algorithm 1 is defined, Algorithm 2's v_in, v_out are parallel
    straight = np.array([-0.5, 0.15, 0]) + s * np.array([1.0, 0, 0])
    b1, v1, _, v2, _ = _run(cloud, straight)
    assert v1 and not v2
    assert_close(b1, [0, 0, 1], 0.05)
    # never within r
    far = np.array([-0.5, 1.0, 0]) + s * np.array([1.0, 0, 0])
    _, v1, b2, v2, _ = _run(cloud, far)
    assert v1 and not v2 and np.all(b2 == 0)


@pytest.mark.slow
def test_extraction_of_a_real_plan_matches_numpy():
    sc = ij.load_scenario("static1-compact")
    res = plan(PlanRequest(sc.robot, sc.obstacles, tuple(sc.q_start), tuple(sc.q_goal), "prm"))
    assert res.solved and res.path is not None and res.path.shape == (32, 7)
    assert_close(res.path[0], sc.q_start, 1e-9)
    assert_close(res.path[-1], sc.q_goal, 1e-9)
    model = ij.panda()
    cloud = _cloud(sc.obstacles, 0.03)
    ex = extract_field_vectors(model, cloud, jnp.asarray(res.path, jnp.float32), 2, 0.25)
    fk = [ij.forward_kinematics(model, jnp.asarray(q, jnp.float32)) for q in res.path]
    assert_close(ex.cp_paths[:, 0], np.stack([np.asarray(k.ee_pos) for k in fk]), 1e-5)
    pts = np.asarray(cloud.points)[np.asarray(cloud.valid) & (np.asarray(cloud.obstacle_id) == 0)]
    for i in range(5):
        x = np.asarray(ex.cp_paths[:, i], float)
        d = np.linalg.norm(x[:, None] - pts[None], axis=-1)
        tau = int(np.argmin(d.min(axis=1)))
        v_c = x[min(tau + 1, 31)] - x[max(tau - 1, 0)]
        b = np.cross(pts[np.argmin(d[tau])] - x[tau], v_c)
        assert bool(ex.valid1[i, 0])
        assert_close(ex.b1[i, 0], b / np.linalg.norm(b), 1e-4)
        assert not bool(ex.valid1[i, 1])  # the empty obstacle slot
    # every state of the plan is collision-free according to the MuJoCo judge
    judge = ij.Judge(sc.robot, sc.obstacles)
    assert min(judge.clearance(q).distance for q in res.path) > 0


def test_validity_matches_jax_signed_distance_and_the_judge():
    sc = ij.load_scenario("static2-compact")
    checker = SphereValidity(sc.robot, sc.obstacles)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.2, 1.0, (200, 3))
    obs = ij.stack_obstacles(sc.obstacles)
    ref = np.asarray(ij.world.primitives.scene_signed_distance(obs, obs.pos0, jnp.asarray(pts)))
    d = primitive_distance(checker.shape, checker.size, checker.pos, checker.rot, pts)
    assert_close(d, ref[:, : len(sc.obstacles)], 1e-5)
    judge = ij.Judge(sc.robot, sc.obstacles)
    for q in (sc.q_start, sc.q_goal):
        assert abs(checker.clearance(q) - judge.clearance(q).distance) < 1e-6
    qs = np.stack([sc.q_start, sc.q_goal])
    assert_close(checker.clearance_batch(qs), [checker.clearance(q) for q in qs], 1e-12)


def test_resample_gives_equal_arc_length():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    out = resample(path, 5)
    assert_close(out, [[0, 0], [1, 0], [1, 1], [1, 2], [1, 3]], 1e-12)


def test_bad_plan_requests_are_rejected():
    sc = ij.load_scenario("static1-compact")
    with pytest.raises(ValueError, match="unknown global planner 'astar'"):
        PlanRequest(sc.robot, sc.obstacles, tuple(sc.q_start), tuple(sc.q_goal), "astar")
    with pytest.raises(ValueError, match="time_budget=0"):
        PlanRequest(sc.robot, sc.obstacles, (0.0,) * 7, (0.0,) * 7, time_budget=0)
    res = plan(PlanRequest(sc.robot, sc.obstacles, (0.0, 0.0, 0.0, -0.1, 0, 0.5, 0), sc.q_goal))
    assert res.status in ("invalid start", "solved")


def test_worker_survives_a_kill_and_abandons_late_plans():
    sc = ij.load_scenario("static1-compact")

    def request(planner, budget, rid):
        return PlanRequest(
            sc.robot,
            sc.obstacles,
            tuple(sc.q_start),
            tuple(sc.q_goal),
            planner,
            budget,
            request_id=rid,
        )

    with PlannerWorker() as worker:
        worker.submit(request("rrtconnect", 2.0, 1))
        first = worker.wait(timeout=60)
        assert first is not None and first.solved and first.request_id == 1
        # killed mid-plan (RRT* uses its whole 5 s budget): reported, restarted, usable again
        worker.submit(request("rrtstar", 5.0, 2))
        time.sleep(0.5)
        pid = worker.pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        crashed = worker.wait(timeout=60)
        assert crashed is not None and crashed.status == "crashed" and crashed.request_id == 2
        assert worker.restarts == 1 and worker.pid != pid
        # a plan that takes longer than its deadline is abandoned; poll never blocks meanwhile
        worker.submit(request("rrtstar", 5.0, 3), deadline=1.0)
        assert worker.poll() is None and worker.busy
        late = worker.wait(timeout=120)
        assert late is not None and late.status == "timeout" and late.path is None
        assert worker.restarts == 2 and worker.failures == ["crashed", "timeout"]
        worker.submit(request("prm", 2.0, 4))
        again = worker.wait(timeout=60)
        assert again is not None and again.solved and again.request_id == 4


def test_collision_pipeline_validity_agrees_with_the_clearance():
    sc = ij.load_scenario("static2-compact")
    margin = 0.01
    checker = SphereValidity(sc.robot, sc.obstacles, margin)
    model = sc.robot.model()
    rng = np.random.default_rng(1)
    qs = rng.uniform(np.asarray(model.q_lower), np.asarray(model.q_upper), (300, 7))
    clear = checker.clearance_batch(qs)
    valid = np.array([checker.valid(q) for q in qs])
    # away from the boundary: within margin, MuJoCo's sphere-box test is exact only to ~0.1 mm
    decided = np.abs(clear - margin) > 1e-3
    np.testing.assert_array_equal(valid[decided], (clear > margin)[decided])
    assert 0 < valid.sum() < len(valid)  # both outcomes occur in the sample


def test_joint_limit_round_off_is_clipped_and_excursions_reported():
    sc = ij.load_scenario("static1-compact")
    mj = sc.robot.mjmodel()
    hi = mj.jnt_range[:7, 1]
    goal = np.asarray(sc.q_goal, dtype=float).copy()
    goal[0] = hi[0] + 1e-7  # float32 round-off beyond joint 1's limit: planned from the limit
    q_start = tuple(sc.q_start)
    res = plan(PlanRequest(sc.robot, sc.obstacles, q_start, tuple(goal), "rrtconnect", 2.0))
    assert "outside" not in res.status  # judged as any in-bounds goal (it may collide)
    if res.path is not None:
        assert res.path[-1, 0] <= hi[0]
    goal[0] = hi[0] + 1e-3  # a real excursion
    res = plan(PlanRequest(sc.robot, sc.obstacles, q_start, tuple(goal), "rrtconnect", 2.0))
    assert res.status == "invalid goal (outside the joint limits)" and res.path is None


def test_validity_resolution_lets_no_sphere_skip_a_surface():
    """Between two checked states of an edge (RESOLUTION x the joint space's extent apart) no
    collision sphere moves as far as twice its margin-inflated radius, so no surface, however
    thin, lies between two checks unseen. OMPL's default 0.01 moved spheres up to 12 cm (3.7x
    that bound) and let RRTConnect plans pass through static2's 4 cm wall."""
    import mujoco

    m = ij.panda_source().mjmodel()
    d = mujoco.MjData(m)
    lo, hi = m.jnt_range[:7, 0], m.jnt_range[:7, 1]
    step = RESOLUTION * np.linalg.norm(hi - lo)  # OMPL: a fraction of the maximum extent
    spheres = [
        g
        for g in range(m.ngeom)
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]
    bound = 2 * (m.geom_size[spheres, 0] + PlanRequest.margin)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(lo, hi)
        u = rng.normal(size=7)
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        a = d.geom_xpos[spheres].copy()
        d.qpos[:7] = q + step * u / np.linalg.norm(u)
        mujoco.mj_kinematics(m, d)
        worst = max(worst, float((np.linalg.norm(d.geom_xpos[spheres] - a, axis=1) / bound).max()))
    assert worst < 1.0

"""The MuJoCo judge against an independent NumPy sphere-to-primitive signed distance."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PANDA_URDF, random_configs
from test_world import SHAPES, numpy_sdf

import icf_jax as ij
from icf_jax.robot.source import mbm_panda, panda_source
from icf_jax.world.mujoco_scene import Judge
from icf_jax.world.obstacles import Motion, Obstacle

JUDGE_TOLERANCE = 1e-9  # m; MuJoCo's sphere-sphere/box/cylinder distances are analytic


def _numpy_clearance(judge: Judge, obstacles, t=0.0) -> float:
    centres, radii = judge.robot_geom_spheres()
    moved = [Obstacle(o.shape, o.size, tuple(o.position_at(t)), o.quat) for o in obstacles]
    return min(numpy_sdf(o, c) - r for o in moved for c, r in zip(centres, radii, strict=True))


@pytest.mark.parametrize("which", ["embedded", "mbm"])
def test_judge_matches_numpy(which):
    robot = panda_source() if which == "embedded" else mbm_panda(PANDA_URDF)
    judge = Judge(robot, SHAPES)
    model = robot.model()
    qs = random_configs(model, 150, seed=7)
    dists = []
    for q in qs:
        c = judge.clearance(q)
        ref = _numpy_clearance(judge, SHAPES)
        assert abs(c.distance - ref) <= JUDGE_TOLERANCE, (c, ref)
        assert c.colliding == (ref < 0)
        dists.append(ref)
    # the sample covers both collisions and clear configurations
    assert min(dists) < 0 < max(dists)


def test_judge_moves_obstacles_with_time():
    ball = Obstacle("sphere", (0.05,), (0.3, 0.0, 1.5), motion=Motion.constant((0.0, 0.0, -0.5)))
    judge = Judge(panda_source(), [ball])
    q = ij.PANDA_HOME
    for t in (0.0, 1.0, 1.5, 2.0):
        c = judge.clearance(q, t)
        assert abs(c.distance - _numpy_clearance(judge, [ball], t)) <= JUDGE_TOLERANCE
    # falling onto the hand: clear at first, colliding at t = 2 s (ball at z = 0.5 m)
    assert not judge.clearance(q, 0.0).colliding
    assert judge.clearance(q, 2.0).colliding


def test_judge_rejects_bad_joint_vector():
    judge = Judge(panda_source(), SHAPES)
    with pytest.raises(ValueError, match="7 finite values"):
        judge.clearance(np.zeros(6))
    with pytest.raises(ValueError, match="7 finite values"):
        judge.clearance(np.full(7, np.nan))

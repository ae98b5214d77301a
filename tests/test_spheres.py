"""The sphere cover of collision geometry (capsules, cylinders, boxes), the UR5e built on it,
and scenarios posed for another robot."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import icf_jax as ij
from icf_jax.robot.spheres import cover_spec

TOL = 0.01


def _one_geom(xml_geom: str) -> mujoco.MjSpec:
    return mujoco.MjSpec.from_string(
        f'<mujoco><worldbody><body name="b">{xml_geom}</body></worldbody></mujoco>'
    )


def _inside(kind: str, size: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Exact point-in-solid of a geom at the origin (z axis), NumPy."""
    if kind == "capsule":
        z = np.clip(p[:, 2], -size[1], size[1])
        return np.linalg.norm(p - np.stack([0 * z, 0 * z, z], 1), axis=1) <= size[0]
    if kind == "cylinder":
        return (np.linalg.norm(p[:, :2], axis=1) <= size[0]) & (np.abs(p[:, 2]) <= size[1])
    return np.all(np.abs(p) <= size, axis=1)  # box


def _distance_outside(kind: str, size: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance [m] of points outside the solid to it (0 inside)."""
    if kind == "capsule":
        z = np.clip(p[:, 2], -size[1], size[1])
        d = np.linalg.norm(p - np.stack([0 * z, 0 * z, z], 1), axis=1) - size[0]
        return np.maximum(d, 0.0)
    if kind == "cylinder":
        q = np.stack([np.linalg.norm(p[:, :2], axis=1) - size[0], np.abs(p[:, 2]) - size[1]], 1)
    else:
        q = np.abs(p) - size
    return np.linalg.norm(np.maximum(q, 0.0), axis=1)


@pytest.mark.parametrize(
    ("kind", "size"),
    [("capsule", (0.06, 0.2)), ("cylinder", (0.04, 0.1)), ("box", (0.2, 0.05, 0.02))],
)
def test_cover_contains_the_solid_and_hugs_its_side(kind, size):
    """Every point of the solid lies in some sphere; the spheres reach at most the tolerance
    beyond a capsule, and their radius beyond a cylinder or a box (flat ends, rims), while
    across a box's thin axis the tolerance holds."""
    size_xml = " ".join(str(s) for s in size)
    spec = cover_spec(_one_geom(f'<geom type="{kind}" size="{size_xml}"/>'), TOL)
    mj = spec.compile()
    spheres = [g for g in range(mj.ngeom) if mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
    assert spheres and mj.geom_contype[0] == 0 and mj.geom_conaffinity[0] == 0  # now a visual
    c, r = mj.geom_pos[spheres], mj.geom_size[spheres, 0]
    s = np.asarray(size, dtype=float)
    rng = np.random.default_rng(0)
    box = np.array([s[0], s[0], s[1] + (s[0] if kind == "capsule" else 0)]) if kind != "box" else s
    p = rng.uniform(-box, box, (20000, 3))
    p = p[_inside(kind, s, p)]
    covered = np.any(np.linalg.norm(p[:, None] - c[None], axis=-1) <= r[None] + 1e-12, axis=1)
    assert covered.all(), f"{(~covered).sum()} of {len(p)} points uncovered"
    # the sphere surfaces: how far they reach outside the solid
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    surface = (c[:, None] + r[:, None, None] * u[None]).reshape(-1, 3)
    reach = _distance_outside(kind, s, surface)
    limit = TOL if kind == "capsule" else float(r[0])
    assert reach.max() <= limit + 1e-9, reach.max()
    if kind == "box":  # across the thin axis (z): no more than the tolerance
        assert np.max(np.abs(surface[:, 2]) - s[2]) <= TOL + 1e-9


def test_unknown_geom_kind_and_bad_tolerance_are_named():
    spec = _one_geom('<geom type="plane" size="1 1 1"/>')
    cover_spec(spec, TOL)  # planes are left alone
    with pytest.raises(ValueError, match="tolerance"):
        cover_spec(_one_geom('<geom type="box" size="1 1 1"/>'), 0.0)
    with pytest.raises(ValueError, match="larger tolerance"):
        cover_spec(_one_geom('<geom type="box" size="1 1 0.001"/>'), 1e-4)


@pytest.mark.slow
def test_ur5e_is_the_published_kinematics_with_generated_spheres():
    """At zero the tool tip is where UR's DH parameters put the flange plus the 12 cm tool; every
    collision geom of the loaded model is a sphere; six joints at pi rad/s."""
    model = ij.ur5e_source().model()
    kin = ij.forward_kinematics(model, np.zeros(6))
    expected = [-0.425 - 0.3922, -(0.1333 + 0.0996 + 0.12), 0.1625 - 0.0997]
    np.testing.assert_allclose(np.asarray(kin.ee_pos), expected, atol=1e-6)
    assert model.num_joints == 6 and model.num_spheres >= 30
    np.testing.assert_allclose(np.asarray(model.dq_max), np.pi, atol=1e-3)
    mj = ij.ur5e_source().mjmodel()
    colliding = [g for g in range(mj.ngeom) if mj.geom_contype[g] or mj.geom_conaffinity[g]]
    assert all(mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE for g in colliding)


@pytest.mark.slow
def test_a_scenario_posed_for_the_ur5e_reaches_the_same_poses():
    """static1 for the UR5e: its start configuration puts the tool where the Panda's start put
    the hand, its goal configuration reaches the goal pose; both free and inside the limits."""
    sc = ij.load_scenario("static1")
    ur = ij.for_robot(sc, ij.robot_source("ur5e"))
    assert ur.robot == ij.ur5e_source() and ur.obstacles == sc.obstacles
    panda = ij.panda()
    model = ur.robot.model()
    start = ij.forward_kinematics(panda, np.asarray(sc.q_start, np.float32))
    for q, pos, rot in ((ur.q_start, start.ee_pos, start.ee_rot), (ur.q_goal, sc.goal_pos,
                                                                   sc.goal_rot)):  # fmt: skip
        kin = ij.forward_kinematics(model, np.asarray(q, np.float32))
        np.testing.assert_allclose(np.asarray(kin.ee_pos), np.asarray(pos), atol=2e-3)
        np.testing.assert_allclose(np.asarray(kin.ee_rot), np.asarray(rot), atol=2e-2)
    assert ij.for_robot(sc, sc.robot) is sc
    with pytest.raises(ij.RobotModelError, match="unknown robot 'ur10'"):
        ij.robot_source("ur10")


@pytest.mark.slow
def test_random_problems_for_the_ur5e_are_its_own_and_free():
    """The generator makes problems for the UR5e (``icf bench random --robot ur5e``): six-joint
    start and goal within its limits, free of the obstacles by the judge at t = 0."""
    from icf_jax.world.generator import random_scenario
    from icf_jax.world.mujoco_scene import Judge

    ur = ij.ur5e_source()
    model = ur.model()
    for seed in range(2):
        sc = random_scenario(seed, robot=ur)
        judge = Judge(ur, sc.obstacles)
        for q in (sc.q_start, sc.q_goal):
            assert len(q) == 6
            assert np.all(q >= np.asarray(model.q_lower)) and np.all(q <= np.asarray(model.q_upper))
            assert judge.clearance(np.asarray(q), 0.0).distance > 0

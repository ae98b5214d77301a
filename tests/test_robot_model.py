"""RobotModel extraction from MuJoCo models, the embedded Panda, and clear errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import PANDA_URDF, URDF_SITES, assert_close

import icf_jax as ij

# Franka Control Interface documentation, "Robot and interface specifications".
FRANKA_Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
FRANKA_Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
FRANKA_DQ_MAX = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]


def test_embedded_panda_contents():
    model = ij.panda(dtype=jnp.float64)
    assert model.num_joints == 7
    assert model.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    assert model.num_spheres == 59
    assert model.cp_names == (
        "cp_elbow",
        "cp_forearm",
        "cp_link5",
        "cp_wrist",
        "cp_hand",
        "cp_lfinger",
        "cp_rfinger",
    )
    assert model.body_names[model.ee_body] == "hand"
    assert_close(model.q_lower, FRANKA_Q_MIN, 0)
    assert_close(model.q_upper, FRANKA_Q_MAX, 0)
    assert_close(model.dq_max, FRANKA_DQ_MAX, 0)
    assert all(model.joint_is_hinge)
    assert float(jnp.min(model.sphere_radius)) > 0


def test_urdf_model_reads_velocity_limits_and_sites(urdf_mj):
    model = ij.RobotModel.from_mjmodel(urdf_mj)
    assert model.num_joints == 7 and model.num_spheres == 59
    assert model.cp_names == tuple(n for n in URDF_SITES if n.startswith("cp_"))
    assert_close(model.dq_max, [2.3925] * 4 + [2.871] * 3, 1e-6)
    # panda_grasptarget is fused into link7 by MuJoCo; the site keeps its offset 0.107 + 0.105.
    assert model.body_names[model.ee_body] == "panda_link7"
    assert_close(model.ee_pos, [0, 0, 0.212], 1e-7)


def test_model_is_a_pytree_and_casts():
    model = ij.panda(dtype=jnp.float64)
    leaves = jax.tree.leaves(model)
    assert all(leaf.dtype == jnp.float64 for leaf in leaves)
    m32 = model.astype(jnp.float32)
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree.leaves(m32))
    assert jax.tree.structure(m32) == jax.tree.structure(model)


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "nope.xml"
    with pytest.raises(FileNotFoundError, match="nope.xml"):
        ij.load_mjmodel(path)


def test_malformed_mjcf_is_named(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><body></worldbody></mujoco>")
    with pytest.raises(ij.RobotModelError, match=r"broken\.xml.*XML"):
        ij.load_mjmodel(path)


def _write(tmp_path, body: str, name: str = "arm.xml"):
    path = tmp_path / name
    path.write_text(
        "<mujoco><custom><numeric name='icf_velocity_limits' data='1'/></custom>"
        f"<worldbody>{body}</worldbody></mujoco>"
    )
    return path


def test_missing_end_effector_site_is_named(tmp_path):
    path = _write(tmp_path, "<body><joint type='hinge'/><geom type='sphere' size='0.1'/></body>")
    mj = ij.load_mjmodel(path)
    with pytest.raises(ij.RobotModelError, match="no end-effector site 'ee'"):
        ij.RobotModel.from_mjmodel(mj)
    # Adding the site through load_mjmodel fixes it; a wrong body name is named.
    mj = ij.load_mjmodel(path, sites={"ee": ("world", (0, 0, 0))})
    assert ij.RobotModel.from_mjmodel(mj).num_joints == 1
    with pytest.raises(ij.RobotModelError, match="no body 'hand'"):
        ij.load_mjmodel(path, sites={"ee": ("hand", (0, 0, 0))})


def test_unsupported_joint_type_is_named(tmp_path):
    path = _write(
        tmp_path,
        "<body><joint name='float' type='free'/><geom type='sphere' size='0.1'/>"
        "<site name='ee'/></body>",
    )
    with pytest.raises(ij.RobotModelError, match=r"'float' \(free\)"):
        ij.RobotModel.from_mjmodel(ij.load_mjmodel(path))


def test_missing_velocity_limits_and_spheres_are_named(tmp_path):
    path = tmp_path / "nolimits.xml"
    path.write_text(
        "<mujoco><worldbody><body><joint type='hinge'/><geom type='capsule' size='0.1 0.2'/>"
        "<site name='ee'/></body></worldbody></mujoco>"
    )
    mj = ij.load_mjmodel(path)
    with pytest.raises(ij.RobotModelError, match="no joint velocity limits"):
        ij.RobotModel.from_mjmodel(mj)
    with pytest.raises(ij.RobotModelError, match="no collision spheres"):
        ij.RobotModel.from_mjmodel(mj, velocity_limits=[1.0])
    with pytest.raises(ij.RobotModelError, match=r"velocity limits \[-1\.0\] invalid"):
        ij.RobotModel.from_mjmodel(mj, velocity_limits=[-1.0])


def test_slide_joint_and_reference_angle(tmp_path):
    """A slide joint and a hinge with a non-zero reference (qpos0) match MuJoCo too."""
    import mujoco

    path = _write(
        tmp_path,
        "<body pos='0.1 0 0'><joint type='slide' axis='1 1 0'/><geom type='sphere' size='0.1'/>"
        "<body pos='0 0.2 0' euler='0.3 0 0'><joint type='hinge' axis='0 1 0' pos='0.05 0 0' "
        "ref='0.4'/><geom type='sphere' size='0.05' pos='0.1 0 0'/><site name='ee' pos='0 0 0.3'/>"
        "</body></body>",
    ).read_text()
    path = path.replace("data='1'", "data='1 1'")
    mj = mujoco.MjModel.from_xml_string(path)
    model = ij.RobotModel.from_mjmodel(mj, dtype=jnp.float64)
    d = mujoco.MjData(mj)
    for q in np.random.default_rng(0).uniform(-1, 1, size=(20, 2)):
        d.qpos[:] = q
        mujoco.mj_kinematics(mj, d)
        mujoco.mj_comPos(mj, d)
        kin = ij.forward_kinematics(model, q)
        jp, jr = np.zeros((3, 2)), np.zeros((3, 2))
        mujoco.mj_jacSite(mj, d, jp, jr, 0)
        assert_close(kin.ee_pos, d.site_xpos[0], 1e-12)
        assert_close(kin.ee_rot.reshape(9), d.site_xmat[0], 1e-12)
        assert_close(ij.jacobians(model, kin).ee, np.vstack([jp, jr]), 1e-12)


def test_urdf_path_exists():
    assert PANDA_URDF.exists(), f"test data missing: {PANDA_URDF}"

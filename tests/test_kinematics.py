"""Pure-JAX kinematics against C MuJoCo, MJX, finite differences, vmap and jit caching."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import assert_close, random_configs

import icf_jax as ij

N_CONFIGS = 200


def _all_outputs(model: ij.RobotModel, q):
    kin = ij.forward_kinematics(model, q)
    return (
        kin,
        ij.jacobians(model, kin),
        ij.body_jacobians(model, kin),
        ij.sphere_jacobians(model, kin),
    )


_batched = jax.jit(jax.vmap(_all_outputs, in_axes=(None, 0)))


def _mujoco_reference(mj: mujoco.MjModel, qs: np.ndarray) -> dict[str, np.ndarray]:
    """Everything the JAX code computes, from C MuJoCo (mj_kinematics, mj_comPos, mj_jac*)."""
    d = mujoco.MjData(mj)
    ee = mj.site("ee").id
    cps = [i for i in range(mj.nsite) if mj.site(i).name.startswith("cp_")]
    spheres = [
        g
        for g in range(mj.ngeom)
        if mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        and (mj.geom_contype[g] or mj.geom_conaffinity[g])
    ]
    out: dict[str, list] = {
        k: []
        for k in (
            "xpos",
            "xmat",
            "ee_pos",
            "ee_rot",
            "cp_pos",
            "sphere_pos",
            "J_ee",
            "J_cp",
            "J_body",
            "J_sphere",
        )
    }
    jp, jr = np.zeros((3, mj.nv)), np.zeros((3, mj.nv))
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_kinematics(mj, d)
        mujoco.mj_comPos(mj, d)
        out["xpos"].append(d.xpos.copy())
        out["xmat"].append(d.xmat.reshape(-1, 3, 3).copy())
        out["ee_pos"].append(d.site_xpos[ee].copy())
        out["ee_rot"].append(d.site_xmat[ee].reshape(3, 3).copy())
        out["cp_pos"].append(d.site_xpos[cps].copy())
        out["sphere_pos"].append(d.geom_xpos[spheres].copy())
        mujoco.mj_jacSite(mj, d, jp, jr, ee)
        out["J_ee"].append(np.vstack([jp, jr]))
        cp_j = []
        for s in cps:
            mujoco.mj_jacSite(mj, d, jp, None, s)
            cp_j.append(jp.copy())
        out["J_cp"].append(np.array(cp_j))
        body_j = []
        for b in range(mj.nbody):
            mujoco.mj_jacBody(mj, d, jp, jr, b)
            body_j.append(np.vstack([jp, jr]))
        out["J_body"].append(np.array(body_j))
        sphere_j = []
        for g in spheres:
            mujoco.mj_jacGeom(mj, d, jp, None, g)
            sphere_j.append(jp.copy())
        out["J_sphere"].append(np.array(sphere_j))
    return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope="module", params=["panda_mj", "urdf_mj", "ur5e_mj"])
def mj_and_reference(request):
    mj = request.getfixturevalue(request.param)
    model = ij.RobotModel.from_mjmodel(mj, dtype=jnp.float64)
    qs = random_configs(model, N_CONFIGS, seed=1)
    return mj, qs, _mujoco_reference(mj, qs)


@pytest.mark.parametrize(("dtype", "tol"), [(jnp.float64, 1e-9), (jnp.float32, 1e-5)])
def test_matches_mujoco(mj_and_reference, dtype, tol):
    mj, qs, ref = mj_and_reference
    model = ij.RobotModel.from_mjmodel(mj, dtype=dtype)
    kin, jac, body_jac, sphere_jac = _batched(model, jnp.asarray(qs, dtype=dtype))
    assert kin.ee_pos.dtype == dtype and jac.ee.dtype == dtype
    assert_close(kin.body_pos, ref["xpos"], tol)
    assert_close(kin.body_rot, ref["xmat"], tol)
    assert_close(kin.ee_pos, ref["ee_pos"], tol)
    assert_close(kin.ee_rot, ref["ee_rot"], tol)
    assert_close(kin.cp_pos, ref["cp_pos"], tol)
    assert_close(kin.sphere_pos, ref["sphere_pos"], tol)
    assert_close(jac.ee, ref["J_ee"], tol)
    assert_close(jac.cp, ref["J_cp"], tol)
    assert_close(body_jac, ref["J_body"], tol)
    assert_close(sphere_jac, ref["J_sphere"], tol)


@pytest.mark.slow
def test_matches_mjx(panda_mj):
    from mujoco import mjx

    model = ij.panda(dtype=jnp.float64)
    qs = random_configs(model, 3, seed=2)
    mx = mjx.put_model(panda_mj)

    @jax.jit
    def mjx_positions(q):
        d = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=q))
        return d.xpos, d.site_xpos, d.geom_xpos

    for q in qs:
        xpos, site_xpos, geom_xpos = mjx_positions(jnp.asarray(q, dtype=jnp.float32))
        kin = ij.forward_kinematics(model, q)
        # MJX computes in float32 here; tolerance accordingly.
        assert_close(kin.body_pos, xpos, 1e-5)
        assert_close(kin.ee_pos, site_xpos[panda_mj.site("ee").id], 1e-5)
        assert_close(kin.sphere_pos, geom_xpos, 1e-5)


def _rotation_rate(rot_plus, rot_minus, rot, h):
    """World angular velocity from a central difference of rotation matrices."""
    w = (rot_plus - rot_minus) / (2 * h) @ rot.T
    return np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]]) / 2


@pytest.mark.parametrize("robot", ["panda", "ur5e"])
def test_jacobians_match_finite_differences(robot):
    model = ij.robot_source(robot).model(dtype=jnp.float64)
    fk = jax.jit(ij.forward_kinematics)
    h = 1e-6
    for q in random_configs(model, 5, seed=3):
        kin = fk(model, q)
        jac = ij.jacobians(model, kin)
        fd_lin, fd_ang, fd_cp = [], [], []
        for j in range(model.num_joints):
            dq = np.zeros(model.num_joints)
            dq[j] = h
            kp, km = fk(model, q + dq), fk(model, q - dq)
            fd_lin.append((kp.ee_pos - km.ee_pos) / (2 * h))
            fd_ang.append(_rotation_rate(kp.ee_rot, km.ee_rot, np.asarray(kin.ee_rot), h))
            fd_cp.append((kp.cp_pos - km.cp_pos) / (2 * h))
        assert_close(jac.ee[:3], np.array(fd_lin).T, 1e-7)
        assert_close(jac.ee[3:], np.array(fd_ang).T, 1e-7)
        assert_close(jac.cp, np.moveaxis(np.array(fd_cp), 0, -1), 1e-7)


def test_jacfwd_equals_analytic():
    model = ij.panda(dtype=jnp.float64)
    q = random_configs(model, 1, seed=4)[0]
    auto = jax.jacfwd(lambda q: ij.forward_kinematics(model, q).cp_pos)(q)
    assert_close(ij.jacobians(model, ij.forward_kinematics(model, q)).cp, auto, 1e-12)


def test_vmap_equals_loop():
    model = ij.panda(dtype=jnp.float64)
    qs = random_configs(model, 8, seed=5)
    batch = _batched(model, qs)
    single = jax.jit(_all_outputs)
    for i, q in enumerate(qs):
        one = single(model, q)
        for b, s in zip(jax.tree.leaves(batch), jax.tree.leaves(one), strict=True):
            assert_close(b[i], s, 1e-12)


def test_model_as_constant_or_argument_gives_the_same_kinematics():
    """The joint transforms are NumPy constants for a closed-over model, JAX arrays for a traced
    one (the MuJoCo comparison above runs the traced path)."""
    model = ij.panda(dtype=jnp.float64)
    constant = jax.jit(lambda q: _all_outputs(model, q))
    traced = jax.jit(_all_outputs)
    for q in random_configs(model, 4, seed=7):
        pairs = zip(jax.tree.leaves(constant(q)), jax.tree.leaves(traced(model, q)), strict=True)
        for c, t in pairs:
            assert_close(c, t, 1e-12)


def test_second_configuration_does_not_recompile():
    model = ij.panda()
    traces = []

    @jax.jit
    def fk(model, q):
        traces.append(1)
        return ij.jacobians(model, ij.forward_kinematics(model, q)).ee

    qs = random_configs(model, 3, seed=6).astype(np.float32)
    results = [np.asarray(fk(model, q)) for q in qs]
    assert len(traces) == 1
    assert not np.allclose(results[0], results[1])
    # A different (but same-shaped) model of the same robot does not retrace either.
    fk(model.replace(dq_max=model.dq_max * 2), qs[0])
    assert len(traces) == 1


def test_home_pose_is_frankas_ready_pose():
    # Franka's "ready" pose puts the TCP 0.307 m ahead of and 0.487 m above the base, pointing down.
    kin = ij.forward_kinematics(ij.panda(dtype=jnp.float64), ij.PANDA_HOME)
    assert_close(kin.ee_pos, [0.30689, 0.0, 0.48688], 1e-5)
    assert_close(kin.ee_rot, np.diag([1.0, -1.0, -1.0]), 1e-8)


def test_wrong_joint_vector_length_is_named():
    model = ij.panda()
    with pytest.raises(ValueError, match=r"shape \(6,\), expected \(7,\)"):
        ij.forward_kinematics(model, np.zeros(6))
    with pytest.raises(ValueError, match=r"expected \(7,\)"):
        jax.jit(ij.forward_kinematics)(model, np.zeros((2, 7)))

"""Range culling and voxel downsampling: the candidate lists hold every point in range (brute
force as the reference), the culled forces and commands equal the all-points ones, overflow is
counted, and the downsampler matches a plain-Python grouping."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import icf_jax as ij
from icf_jax.control import control_command, make_params
from icf_jax.fields.circular import cp_forces
from icf_jax.world.cloud import PointCloud, cloud_at, cloud_template
from icf_jax.world.downsample import voxel_downsample
from icf_jax.world.neighbours import (
    build_index,
    gather,
    gather_cloud,
    reach_bound,
    robot_grid,
    workspace_grid,
)
from icf_jax.world.obstacles import Obstacle
from icf_jax.world.primitives import stack_obstacles
from icf_jax.world.scenarios import make_scenario
from icf_jax.world.scene import build_world, scene_cloud

RADIUS = 0.25


def shelf() -> tuple[Obstacle, ...]:
    """A bookshelf in front of the Panda: two sides, three boards, a back, and a ball."""
    return (
        Obstacle("box", (0.15, 0.01, 0.4), (0.6, -0.35, 0.4), name="side_l"),
        Obstacle("box", (0.15, 0.01, 0.4), (0.6, 0.35, 0.4), name="side_r"),
        Obstacle("box", (0.15, 0.35, 0.01), (0.6, 0.0, 0.2), name="board_0"),
        Obstacle("box", (0.15, 0.35, 0.01), (0.6, 0.0, 0.45), name="board_1"),
        Obstacle("box", (0.15, 0.35, 0.01), (0.6, 0.0, 0.7), name="board_2"),
        Obstacle("box", (0.01, 0.35, 0.4), (0.76, 0.0, 0.4), name="back"),
        Obstacle("sphere", (0.08,), (0.3, 0.4, 0.3), name="ball"),
    )


def shelf_cloud(spacing=0.02, dtype=jnp.float64) -> PointCloud:
    obs = shelf()
    template = cloud_template(obs, spacing, 40960, dtype=dtype)
    return cloud_at(template, stack_obstacles(obs), 0.0).replace(still=True)


def queries(rng, cloud: PointCloud, k: int) -> np.ndarray:
    """Points near the surfaces (within the radius of some cloud point), and one far away."""
    pts = np.asarray(cloud.points)[np.asarray(cloud.valid)]
    x = pts[rng.integers(0, len(pts), size=k)] + rng.uniform(-0.12, 0.12, size=(k, 3))
    x[-1] = (3.0, 3.0, 3.0)  # nothing near (and outside the grid)
    return x


def test_reach_bound_holds_for_random_configurations():
    model = ij.panda()
    bound = reach_bound(model)
    qs = np.random.default_rng(0).uniform(model.q_lower, model.q_upper, size=(2000, 7))
    kin = jax.vmap(ij.forward_kinematics, in_axes=(None, 0))(model, jnp.asarray(qs, jnp.float32))
    far = np.max(np.linalg.norm(np.asarray(kin.sphere_pos), axis=-1) + model.sphere_radius)
    assert far <= bound
    assert np.max(np.linalg.norm(np.asarray(kin.cp_pos), axis=-1)) <= bound
    assert bound < 2.0 * far  # and not absurdly loose


@pytest.mark.parametrize("cell", [RADIUS / 4, RADIUS / 2])
def test_candidates_hold_every_point_in_range(cell):
    cloud = shelf_cloud()
    spec = workspace_grid(np.zeros(3), 1.2, RADIUS, cell=cell, max_candidates=8192)
    index = build_index(cloud, spec)
    x = queries(np.random.default_rng(1), cloud, 12)
    nb = gather(index, jnp.asarray(x))
    pts, valid = np.asarray(cloud.points), np.asarray(cloud.valid)
    assert int(jnp.sum(nb.overflow)) == 0
    for k in range(len(x)):
        got = np.asarray(nb.index[k])[np.asarray(nb.valid[k])]
        assert len(np.unique(got)) == len(got), "a point listed twice"
        assert np.all(valid[got])
        near = np.flatnonzero(valid & (np.linalg.norm(pts - x[k], axis=1) <= RADIUS))
        assert set(near) <= set(got.tolist()), f"query {k}: {len(set(near) - set(got))} missed"
    assert not np.asarray(nb.valid[-1]).any()


@pytest.mark.slow
def test_overflow_is_counted_not_hidden():
    cloud = shelf_cloud()
    big = workspace_grid(np.zeros(3), 1.2, RADIUS, max_candidates=8192)
    small = workspace_grid(np.zeros(3), 1.2, RADIUS, max_candidates=64)
    x = jnp.asarray(queries(np.random.default_rng(2), cloud, 6))
    full = gather(build_index(cloud, big), x)
    cut = gather(build_index(cloud, small), x)
    counts = np.asarray(full.valid.sum(-1))
    assert counts.max() > 64
    assert_close(cut.overflow, np.maximum(counts - 64, 0), 0)
    assert_close(cut.valid.sum(-1), np.minimum(counts, 64), 0)


@pytest.mark.parametrize("heuristic", [False, True])
def test_culled_forces_equal_all_point_forces(heuristic):
    cloud = shelf_cloud()
    rng = np.random.default_rng(3)
    x = jnp.asarray(queries(rng, cloud, 5))
    xd = jnp.asarray(rng.normal(scale=0.2, size=(5, 3)))
    field_obs = jnp.asarray(rng.normal(size=(5, 8, 3)))
    index = build_index(cloud, workspace_grid(np.zeros(3), 1.2, RADIUS, max_candidates=4096))
    nb = gather(index, x)
    local = gather_cloud(index, nb)
    goal = jnp.asarray([0.5, 0.0, 0.5])
    args = (0.5, RADIUS, 5.0, 50.0, 0.05, goal)
    if heuristic:
        f_all = cp_forces(cloud, x, xd, None, *args)
        f_cut = cp_forces(local, x, xd, None, *args)
    else:
        per_point = jnp.take_along_axis(field_obs, local.obstacle_id[..., None], axis=1)
        f_all = cp_forces(cloud, x, xd, field_obs[:, cloud.obstacle_id], *args)
        f_cut = cp_forces(local, x, xd, per_point, *args)
    for name in ("cf", "repulsive", "fallback", "active", "closest_distance"):
        assert_close(getattr(f_cut, name), getattr(f_all, name), 1e-12)
    assert float(jnp.min(f_all.active[:-1])) > 0  # the near queries see points
    assert int(nb.index[0, f_cut.closest_index]) == int(f_all.closest_index)


def _shelf_scenario():
    q = np.asarray(ij.PANDA_HOME)
    return make_scenario("shelf", "test shelf", q, q + 0.3, shelf())


@pytest.mark.parametrize("method", ["cf-fixed", "cf", "apf"])
def test_culled_command_equals_all_points_command(method):
    """The public step path: a static scene's world with a fixed cloud and its index gives the
    command of the all-points world (float32, the users' configuration)."""
    sc = _shelf_scenario()
    culled = build_world(sc, spacing=0.02, cull=True)
    plain = build_world(sc, spacing=0.02, cull=False)
    assert culled.index is not None and plain.index is None
    model = plain.model
    rng = np.random.default_rng(4)
    params = make_params(model, plain.obstacles.capacity, method)
    params = params.replace(field=jnp.asarray(rng.normal(size=params.field.shape), model.dtype))

    @jax.jit
    def both(q, dq):
        fb = jnp.zeros((), model.dtype)
        cloud = scene_cloud(plain, 0.0)
        a = control_command(params, model, q, dq, cloud, plain.goal_pos, plain.goal_rot, fb)
        b = control_command(
            params, model, q, dq, culled.cloud, plain.goal_pos, plain.goal_rot, fb, culled.index
        )
        return a, b

    seen = 0
    for _ in range(6):
        q = np.asarray(ij.PANDA_HOME) + rng.uniform(-0.6, 0.6, size=7)
        dq = rng.normal(scale=0.3, size=7)
        a, b = both(jnp.asarray(q, model.dtype), jnp.asarray(dq, model.dtype))
        assert int(b.overflow) == 0
        seen += int(np.isfinite(float(a.closest)) and float(a.closest) < RADIUS)
        assert_close(b.f_cp, a.f_cp, 2e-5)
        assert_close(b.f_ee, a.f_ee, 2e-5)
        assert_close(b.dq, a.dq, 2e-5)
    assert seen >= 2  # the end effector was within range of the shelf in some of them


def test_build_world_culls_only_static_scenes():
    sc = _shelf_scenario()
    assert build_world(sc, spacing=0.02).index is not None  # > CULL_MIN_POINTS: by default
    assert build_world(sc, spacing=0.05).index is None
    moving = ij.load_scenario("dynamic1-compact")
    assert build_world(moving).index is None
    with pytest.raises(ValueError, match="range culling needs a static scene"):
        build_world(moving, cull=True)
    index = build_world(sc, spacing=0.02).index
    grid = robot_grid(ij.panda())
    assert index.spec.replace(max_candidates=grid.max_candidates) == grid
    assert index.spec.max_candidates % 128 == 0


@pytest.mark.slow
def test_fitted_budget_bounds_every_query():
    """The fitted budget (the visit-stencil bound) holds any query: dense random queries near the
    shelf never overflow it, and it is not absurdly loose."""
    from icf_jax.world.neighbours import candidate_bound, fitted

    cloud = shelf_cloud(spacing=0.03, dtype=jnp.float32)
    index = fitted(build_index(cloud, robot_grid(ij.panda(), max_candidates=64)))
    x = queries(np.random.default_rng(7), cloud, 3000)
    nb = jax.vmap(lambda p: gather(index, p[None]))(jnp.asarray(x, jnp.float32))
    seen = int(jnp.max(nb.valid.sum(-1) + nb.overflow))
    assert int(jnp.sum(nb.overflow)) == 0
    assert seen <= candidate_bound(index) <= 3 * seen


def _reference_downsample(cloud: PointCloud, voxel: float) -> dict:
    """Plain-Python grouping: key -> (mean position, mean normal, mean velocity, id)."""
    pts, nrm = np.asarray(cloud.points), np.asarray(cloud.normals)
    vel, ids = np.asarray(cloud.velocities), np.asarray(cloud.obstacle_id)
    valid = np.asarray(cloud.valid)
    lo = pts[valid].min(axis=0)
    groups: dict = {}
    for i in np.flatnonzero(valid):
        a = int(np.argmax(np.abs(nrm[i])))
        key = (*np.floor((pts[i] - lo) / voxel).astype(int).tolist(), a, nrm[i, a] > 0, ids[i])
        groups.setdefault(key, []).append(i)
    out = {}
    for key, members in groups.items():
        n = nrm[members].mean(axis=0)
        out[key] = (pts[members].mean(0), n / np.linalg.norm(n), vel[members].mean(0), key[-1])
    return out


def test_voxel_downsample_matches_plain_grouping():
    rng = np.random.default_rng(5)
    cloud = shelf_cloud(spacing=0.015)
    cloud = cloud.replace(velocities=jnp.asarray(rng.normal(size=cloud.points.shape)), still=False)
    voxel = 0.04
    down = voxel_downsample(cloud, voxel, capacity=8192)
    ref = _reference_downsample(cloud, voxel)
    valid = np.asarray(down.valid)
    assert valid.sum() == len(ref)
    got = sorted(
        zip(
            np.asarray(down.points)[valid].tolist(),
            np.asarray(down.normals)[valid].tolist(),
            np.asarray(down.velocities)[valid].tolist(),
            np.asarray(down.obstacle_id)[valid].tolist(),
            strict=True,
        )
    )
    want = sorted((p.tolist(), n.tolist(), v.tolist(), int(i)) for p, n, v, i in ref.values())
    for (p, n, v, i), (pw, nw, vw, iw) in zip(got, want, strict=True):
        assert i == iw
        assert_close(p, pw, 1e-12)
        assert_close(n, nw, 1e-12)
        assert_close(v, vw, 1e-12)
    # the two faces of a 2 cm board stay apart in a 4 cm voxel: normals up and down both kept
    board = np.asarray(down.obstacle_id)[valid] == 3
    nz = np.asarray(down.normals)[valid][board, 2]
    assert (nz > 0.9).any() and (nz < -0.9).any()


def test_voxel_downsample_rejects_bad_input():
    cloud = shelf_cloud(spacing=0.05)
    with pytest.raises(ij.ObstacleError, match="voxel size -1"):
        voxel_downsample(cloud, -1.0)
    with pytest.raises(ij.ObstacleError, match="more than the capacity 10"):
        voxel_downsample(cloud, 0.01, capacity=10)

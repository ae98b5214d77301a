"""Candidate lists kept across commands (world.skin): anywhere within the skin of the anchor the
kept lists give the forces of every point (brute force as the reference), and the public
Controller with kept lists gives the command of the one that gathers at every call."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from test_neighbours import RADIUS, _shelf_scenario, queries, shelf_cloud

from icf_jax.control import make_params
from icf_jax.fields.circular import cp_forces
from icf_jax.fields.potential import apf_force
from icf_jax.planners.reactive import Controller
from icf_jax.world.neighbours import build_index, robot_grid, workspace_grid
from icf_jax.world.scene import build_world, scene_cloud
from icf_jax.world.skin import build_skin, moved

SKIN = 0.03


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("heuristic", [False, True])
def test_kept_lists_give_every_points_forces_within_the_skin(heuristic):
    rng = np.random.default_rng(5)
    cloud = shelf_cloud()
    # half the normals flipped (as a sensor's estimate may have them): then the closest point of
    # a query is often one its facing cut drops, which the nearest rule must keep
    sign = rng.choice([-1.0, 1.0], size=(cloud.points.shape[0], 1))
    cloud = cloud.replace(normals=cloud.normals * sign)
    k = 6
    anchor = jnp.asarray(queries(rng, cloud, k))
    index = build_index(cloud, workspace_grid(np.zeros(3), 1.2, RADIUS + SKIN, max_candidates=8192))
    facing = jnp.ones(k, bool)
    nearest = jnp.arange(k) == 0
    skin = build_skin(index, anchor, RADIUS, SKIN, 4096, facing, nearest)
    assert int(skin.index_overflow) == 0 and int(jnp.max(skin.count)) <= 4096
    # the facing cut keeps fewer points than the ball of reach + skin
    pts = np.asarray(cloud.points)[np.asarray(cloud.valid)]
    ball = np.linalg.norm(pts[None] - np.asarray(anchor)[:, None], axis=-1) <= RADIUS + SKIN
    count = np.asarray(skin.count)
    assert np.all(count[1:] <= ball.sum(-1)[1:]) and count[1:-1].sum() < ball.sum(-1)[1:-1].sum()
    field_obs = jnp.asarray(rng.normal(size=(k, 8, 3)))
    goal = jnp.asarray([0.5, 0.0, 0.5])
    args = (0.5, RADIUS, 5.0, 50.0, 0.05, goal)
    for trial in range(4):
        # every query moved by up to the skin (the last trial: exactly the skin)
        step = _unit(rng.normal(size=(k, 3))) * SKIN * (1.0 if trial == 3 else rng.uniform())
        x = anchor + jnp.asarray(step)
        assert float(moved(skin, x)) <= SKIN * (1 + 1e-9)
        xd = jnp.asarray(rng.normal(scale=0.2, size=(k, 3)))
        local = skin.cloud
        if heuristic:
            f_all = cp_forces(cloud, x, xd, None, *args)
            f_kept = cp_forces(local, x, xd, None, *args)
        else:
            per_point = jnp.take_along_axis(field_obs, local.obstacle_id[..., None], axis=1)
            f_all = cp_forces(cloud, x, xd, field_obs[:, cloud.obstacle_id], *args)
            f_kept = cp_forces(local, x, xd, per_point, *args)
            # the same with each kept point's n x b computed once, at the build
            with_current = build_skin(index, anchor, RADIUS, SKIN, 4096, facing, nearest, field_obs)
            f_pre = cp_forces(with_current.cloud, x, xd, None, *args, with_current.current)
            for name in ("cf", "repulsive", "fallback", "active", "closest_distance"):
                assert_close(getattr(f_pre, name), getattr(f_all, name), 1e-12)
        for name in ("cf", "repulsive", "fallback", "active", "closest_distance"):
            assert_close(getattr(f_kept, name), getattr(f_all, name), 1e-12)
        assert float(jnp.min(f_all.active[:-1])) > 0  # the near queries see points


def test_kept_lists_without_the_facing_cut_give_apf_its_forces():
    cloud = shelf_cloud()
    rng = np.random.default_rng(6)
    k = 4
    anchor = jnp.asarray(queries(rng, cloud, k))
    index = build_index(cloud, workspace_grid(np.zeros(3), 1.2, RADIUS + SKIN, max_candidates=8192))
    off = jnp.zeros(k, bool)
    skin = build_skin(index, anchor, RADIUS, SKIN, 4096, off, off)
    x = anchor + jnp.asarray(_unit(rng.normal(size=(k, 3))) * SKIN * 0.9)
    for i in range(k):
        one = skin.cloud.replace(
            points=skin.cloud.points[i],
            normals=skin.cloud.normals[i],
            velocities=skin.cloud.velocities[i],
            obstacle_id=skin.cloud.obstacle_id[i],
            valid=skin.cloud.valid[i],
        )
        assert_close(
            apf_force(one, x[i], 8, 0.01, RADIUS), apf_force(cloud, x[i], 8, 0.01, RADIUS), 1e-12
        )


@pytest.mark.slow
@pytest.mark.parametrize("method", ["cf-fixed", "apf"])
def test_controller_with_kept_lists_gives_the_gathering_command(method):
    """The public path along a motion: kept lists (rebuilt a few times) give the command of
    gathering at every call, float32, and the lists grow their slots instead of dropping."""
    sc = _shelf_scenario()
    world = build_world(sc, spacing=0.02, cull=False)
    model = world.model
    cloud = scene_cloud(world, 0.0)
    index = build_index(cloud, robot_grid(model, radius=RADIUS + 0.02))
    rng = np.random.default_rng(7)
    params = make_params(model, world.obstacles.capacity, method)
    params = params.replace(field=jnp.asarray(rng.normal(size=params.field.shape), model.dtype))
    goal_pos, goal_rot = np.asarray(world.goal_pos), np.asarray(world.goal_rot)
    kept = Controller(model, params, goal_pos, goal_rot, skin=0.02)
    every = Controller(model, params, goal_pos, goal_rot, skin=0.0)
    q0 = np.asarray(sc.q_start) + 0.2
    direction = rng.uniform(-1, 1, size=7)
    steps = 40
    for t in range(steps):
        q = q0 + 0.004 * t * direction
        dq = rng.normal(scale=0.3, size=7)
        if t == steps // 2:  # a NaN q is refused by name and leaves no list behind it
            with pytest.raises(ValueError, match="joint positions q"):
                kept.command(q * np.nan, dq, cloud, index=index)
        # float32 sums in another order (kept slots vs gathered candidates): 2.4e-5 rad/s seen
        # on an AVX-512 CPU, where XLA vectorises the sums differently
        assert_close(
            kept.command(q, dq, cloud, index=index), every.command(q, dq, cloud, index=index), 1e-4
        )
    assert 2 <= kept.rebuilds < steps // 2 and every.rebuilds == 0
    assert kept._slots >= int(np.max(np.asarray(kept._skin[1].count)))
    # an index without room for the skin: gathered at every call, the same command
    tight = build_index(cloud, robot_grid(model, radius=RADIUS))
    before = kept.rebuilds
    assert_close(
        kept.command(q0, np.zeros(7), cloud, index=tight),
        every.command(q0, np.zeros(7), cloud, index=tight),
        1e-6,
    )
    assert kept.rebuilds == before

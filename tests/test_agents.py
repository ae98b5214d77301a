"""Batched agent rollouts (vmap over parameter and field-vector sets) and the cost function."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import icf_jax as ij
from icf_jax.agents.batch import predict, predict_batch, snapshot_world, stack_agents
from icf_jax.agents.cost import default_cost_weights, trajectory_cost
from icf_jax.agents.rollout import initial_state
from icf_jax.control import make_params
from icf_jax.world.scene import build_world

STEPS = 60


def _agents(world, q_start, n, seed):
    rng = np.random.default_rng(seed)
    base = make_params(world.model, world.obstacles.capacity, "cf-fixed")
    params = []
    for _ in range(n):
        b = rng.normal(size=base.field.shape)
        b /= np.linalg.norm(b, axis=-1, keepdims=True)
        params.append(
            base.replace(
                field=jnp.asarray(b, base.field.dtype),
                k_cf=jnp.asarray(rng.uniform(0.2, 1.0), base.k_cf.dtype),
            )
        )
    state = initial_state(world.model, q_start)
    return stack_agents(params), stack_agents([state] * n)


@pytest.mark.slow
def test_batch_equals_single_rollouts_and_does_not_recompile():
    sc = ij.load_scenario("dynamic2-compact")
    world = snapshot_world(build_world(sc), jnp.float32(0.5))
    params, states = _agents(world, sc.q_start, 4, seed=0)
    traces = []

    @jax.jit
    def run(params, states, world):
        traces.append(1)
        return predict_batch(params, states, world, STEPS)

    _, batch = run(params, states, world)
    single = jax.jit(predict, static_argnums=3)
    for i in range(4):
        p_i = jax.tree.map(lambda x, i=i: x[i], params)
        s_i = jax.tree.map(lambda x, i=i: x[i], states)
        _, one = single(p_i, s_i, world, STEPS)
        # float32 under the reassociating XLA flags: the batched and the single program sum in
        # different orders (1.0e-5 rad seen on an AMD EPYC host after these steps)
        assert_close(batch.q[i], one.q, 5e-5)
        assert_close(batch.clearance[i], one.clearance, 5e-5)
    # new agents (other field vectors and gains) and a moved scene: no retrace
    params2, states2 = _agents(world, sc.q_start, 4, seed=1)
    moved = snapshot_world(build_world(sc), jnp.float32(2.0))
    _, batch2 = run(params2, states2, moved)
    assert len(traces) == 1
    assert not np.allclose(np.asarray(batch.q), np.asarray(batch2.q))


def test_snapshot_moves_obstacles_on_at_their_current_velocity():
    sc = ij.load_scenario("dynamic2-compact")
    world = build_world(sc)
    snap = snapshot_world(world, jnp.float32(1.0))
    pos_then, vel_then = ij.obstacle_states(world.obstacles, 1.0)
    pos_snap, vel_snap = ij.obstacle_states(snap.obstacles, 0.5)
    assert_close(pos_snap, np.asarray(pos_then) + 0.5 * np.asarray(vel_then), 1e-5)
    assert_close(vel_snap, vel_then, 1e-6)


@pytest.mark.slow
def test_cost_terms_match_numpy():
    sc = ij.load_scenario("static1-compact")
    world = build_world(sc)
    params, states = _agents(world, sc.q_start, 2, seed=2)
    _, traces = predict_batch(params, states, world, STEPS)
    w = default_cost_weights()
    terms = jax.vmap(trajectory_cost, in_axes=(0, None, None))(traces, world, w)
    for i in range(2):
        ee, q = np.asarray(traces.ee_pos[i], float), np.asarray(traces.q[i], float)
        clear = np.asarray(traces.clearance[i], float)
        goal = 100 * np.linalg.norm(ee[-1] - sc.goal_pos)
        path = 10 * np.sum(np.linalg.norm(np.diff(ee, axis=0), axis=1))
        safe = 0.01 / max(clear.min(), 1e-3)
        lo, hi = np.asarray(world.model.q_lower), np.asarray(world.model.q_upper)
        joint = 10 * np.mean(np.sum(np.maximum(0, 0.1 - np.minimum(q - lo, hi - q)) ** 2, axis=1))
        assert_close(terms.goal[i], goal, 1e-3)
        assert_close(terms.path[i], path, 1e-3)
        assert_close(terms.safety[i], safe, 1e-6)
        assert_close(terms.joint_limits[i], joint, 1e-4)
        hit = np.flatnonzero(clear < 0)
        expected = 1e4 * (len(clear) - hit[0]) / len(clear) if len(hit) else 0.0
        assert_close(terms.collision[i], expected, 1e-3)
    # the clearance in the trace agrees with the MuJoCo judge at the same configurations
    judge = ij.Judge(sc.robot, sc.obstacles)
    for k in (0, STEPS // 2, STEPS):
        q = np.asarray(traces.q[0, k], float)
        assert abs(judge.clearance(q).distance - float(traces.clearance[0, k])) < 1e-5


@pytest.mark.slow
def test_plan_following_reference_and_tracking():
    """``at_reference`` interpolates the reference as NumPy does (held at its end), and a
    plan-following controller brings the joints along a reference to its last configuration."""
    from icf_jax.agents.rollout import at_reference, rollout
    from icf_jax.control import REF_WAYPOINTS
    from icf_jax.world.obstacles import Obstacle
    from icf_jax.world.scenarios import make_scenario

    q0 = np.asarray(ij.PANDA_HOME, float)
    far = (Obstacle("sphere", (0.1,), (2.5, 2.5, 2.5)),)  # out of reach: no forces
    sc = make_scenario("far", "tracking", q0, q0 + 0.3, far)
    world = build_world(sc)
    model = world.model
    s = np.linspace(0.0, 1.0, REF_WAYPOINTS)[:, None]
    path = q0 + s * np.array([0.4, 0.3, -0.3, 0.4, 0.3, -0.3, 0.4])
    params = make_params(model, world.obstacles.capacity, "cf-fixed").replace(
        track=jnp.ones((), model.dtype),
        ref_t0=jnp.asarray(0.5, model.dtype),
        ref_dt=jnp.asarray(0.05, model.dtype),
        ref_path=jnp.asarray(path, model.dtype),
    )

    def ref(t):
        k = np.clip((t - 0.5) / 0.05, 0, REF_WAYPOINTS - 1)
        return np.stack([np.interp(k, np.arange(REF_WAYPOINTS), path[:, j]) for j in range(7)])

    dt = float(params.dt)
    for t in (0.0, 0.5, 0.61, 1.234, 2.049, 5.0):  # 2.049: the step crosses the reference's end
        got = at_reference(params, jnp.asarray(t, model.dtype))
        assert_close(got.q_posture, ref(t), 1e-5)
        assert_close(got.dq_ref, (ref(t + dt) - ref(t)) / dt, 1e-4)  # mean over the step
    off = at_reference(params.replace(track=jnp.zeros((), model.dtype)), jnp.asarray(1.0))
    assert_close(off.q_posture, params.q_posture, 0)
    state = initial_state(model, q0)
    final, _ = jax.jit(rollout, static_argnums=3)(params, state, world, 500)
    assert np.max(np.abs(np.asarray(final.q) - path[-1])) < 0.01
    # velocity-level tracking from the reference's first configuration: exactly on the
    # reference at every step, whether the step is 0.01 s (the robot) or 0.05 s (the agents)
    pure = params.replace(
        ref_t0=jnp.zeros((), model.dtype),
        k_cf=jnp.zeros((), model.dtype),
        k_rep=jnp.zeros((), model.dtype),
        k_track_v=jnp.asarray(10.0, model.dtype),
    )
    for dt in (0.01, 0.05):
        steps = int(round(REF_WAYPOINTS * 0.05 / dt))
        _, states = rollout(pure.replace(dt=jnp.asarray(dt, model.dtype)), state, world, steps)
        t = np.arange(1, steps + 1) * dt
        k = np.clip(t / 0.05, 0, REF_WAYPOINTS - 1)
        want = np.stack([np.interp(k, np.arange(REF_WAYPOINTS), path[:, j]) for j in range(7)], -1)
        assert_close(states.q, want, 1e-4)

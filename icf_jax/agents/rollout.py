"""One control step as a pure function, and rollouts with ``lax.scan``.

``step(params, state, world) -> state`` computes the joint velocity command from the forces on
the end effector and the body control points (``control_command``) and integrates it as the
paper's kinematic simulation does: q(t+1) = q(t) + qd_cmd dT, qd(t+1) = qd_cmd. The real robot
and every predictive agent run this same function; agents differ only in ``params`` (gains and
the field vectors ``field[cp, obstacle]``, control point 0 being the end effector), which is a
pytree so batches can be ``vmap``-ed over it.

Methods (static field ``params.method``):

- ``cf``: Ataka's circular fields — every point's field vector from the velocity heuristic
  (current along the tangential relative velocity); no prediction.
- ``cf-fixed``: the reactive part of CFP/ICF — field vectors given in ``params.field``.
- ``apf``: Khatib's potential field — repulsion from each obstacle's closest point.

All methods share the VLC attraction and the fallback. The priority weight w of the attraction
applies to the circular-field methods; APF uses the plain attraction (k_vlc = 1), as Khatib's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._pytree import PyTree, static
from ..control import (
    damped_pinv,
    joint_command,
    joint_limit_acceleration,
    limit_command,
    nullspace_manipulability,
    nullspace_posture,
)
from ..fields.circular import cp_forces, cp_forces_rigid, safe_norm
from ..fields.goal import k_vlc, priority_weight, rotational_vlc_force, vlc_force
from ..fields.potential import apf_force
from ..robot.kinematics import forward_kinematics, jacobians
from ..robot.model import RobotModel
from ..robot.so3 import rotation_error
from ..world.cloud import CloudTemplate, PointCloud, cloud_at
from ..world.primitives import ObstacleSet

METHODS = ("cf", "cf-fixed", "apf")
# The agent planners (CFP, ICF) start from a 0.1 rad joint-limit margin: with 0.15 the spring on
# joint 5 held the hand 0.055 rad off the goal orientation in static2 (ICF, measured); the
# reactive methods keep 0.15 (APF stalled 1.05 cm from static1's goal with 0.1, measured).
AGENT_JLA_MARGIN = 0.1


class ControlParams(PyTree):
    """Gains and settings of one controller (SI units: m, s, rad); see docs/control.md."""

    dt: Float[Array, ""]  # control period [s]
    v_max: Float[Array, ""]  # end-effector speed limit [m/s]
    w_max: Float[Array, ""]  # end-effector angular speed limit [rad/s]
    v_min: Float[Array, ""]  # minimum speed kept away from the goal [m/s]
    xi: Float[Array, ""]  # goal vicinity in which the robot may slow below v_min [m]
    k_p: Float[Array, ""]
    k_v: Float[Array, ""]
    k_p_rot: Float[Array, ""]
    k_v_rot: Float[Array, ""]
    k_cf: Float[Array, ""]  # circular-field gain [m^2/s^2]
    d_range: Float[Array, ""]  # detection range of the forces [m]
    alpha: Float[Array, ""]  # logistic amplitude f(s) = 1/2 (1 + tanh(alpha - beta s))
    beta: Float[Array, ""]  # [1/m]
    k_rep: Float[Array, ""]  # gain of the repulsive CF-like force and the fallback [m/s^2]
    tau: Float[Array, ""]  # time-to-contact scale of the priority weight w3 [s]
    apf_eta: Float[Array, ""]  # APF gain [m^3/s^2]
    apf_rho_0: Float[Array, ""]  # APF influence distance [m]
    k_jla: Float[Array, ""]  # joint-limit spring [1/s^2]
    # joint-limit spring activation margin [rad]; the agent planners use AGENT_JLA_MARGIN
    jla_margin: Float[Array, ""]
    lambda_0: Float[Array, ""]  # pseudo-inverse damping at a singularity
    m_0: Float[Array, ""]  # manipulability below which damping starts
    k_ns: Float[Array, ""]  # nullspace gain toward higher manipulability (0: off) [1/s^2]
    k_posture: Float[Array, ""]  # nullspace gain toward q_posture (0: off) [1/s^2]
    q_posture: Float[Array, " n"]  # e.g. the global plan's last configuration [rad]
    field: Float[Array, "num_cps_total num_obstacles 3"]  # field vectors b (cp 0: end effector)
    method: str = static(default="cf")


DEFAULTS = dict(
    dt=0.01,
    v_max=0.3,
    w_max=1.0,
    v_min=0.05,
    xi=0.05,
    k_p=4.0,
    k_v=4.0,
    k_p_rot=4.0,
    k_v_rot=4.0,
    k_cf=0.5,
    d_range=0.25,
    alpha=5.0,
    beta=50.0,
    k_rep=2.0,
    tau=0.5,
    apf_eta=0.01,
    apf_rho_0=0.25,
    k_jla=20.0,
    jla_margin=0.15,
    lambda_0=0.1,
    m_0=0.01,
    k_ns=0.0,
    k_posture=0.0,
)


def make_params(
    model: RobotModel, num_obstacles: int, method: str = "cf", **overrides: float
) -> ControlParams:
    """Default parameters (``DEFAULTS``) with ``overrides``; field vectors start as +z."""
    if method not in METHODS:
        raise ValueError(f"unknown reactive method {method!r}; expected one of {METHODS}")
    unknown = set(overrides) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown parameters {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    values = {**DEFAULTS, **overrides}
    for name, v in values.items():
        if not jnp.isfinite(v) or v < 0:
            raise ValueError(f"parameter {name} = {v} must be finite and >= 0")
    if values["dt"] <= 0 or values["v_max"] <= 0 or values["k_v"] <= 0 or values["k_v_rot"] <= 0:
        raise ValueError("dt, v_max, k_v and k_v_rot must be > 0")
    field = jnp.zeros((1 + model.num_cps, max(num_obstacles, 1), 3), model.dtype).at[..., 2].set(1)
    scalars = {k: jnp.asarray(v, dtype=model.dtype) for k, v in values.items()}
    posture = jnp.zeros(model.num_joints, model.dtype)
    return ControlParams(field=field, q_posture=posture, method=method, **scalars)


class RobotState(PyTree):
    """Joint positions [rad], velocities [rad/s], time [s], fallback switch (1.0 = on)."""

    q: Float[Array, " n"]
    dq: Float[Array, " n"]
    t: Float[Array, ""]
    fallback: Float[Array, ""]


def initial_state(model: RobotModel, q, fallback: bool = False) -> RobotState:
    q = jnp.asarray(q, dtype=model.dtype)
    return RobotState(
        q=q,
        dq=jnp.zeros_like(q),
        t=jnp.zeros((), model.dtype),
        fallback=jnp.asarray(float(fallback), model.dtype),
    )


class World(PyTree):
    """What a step needs besides parameters and state: robot, obstacles, cloud template, goal."""

    model: RobotModel
    template: CloudTemplate
    obstacles: ObstacleSet
    goal_pos: Float[Array, " 3"]
    goal_rot: Float[Array, "3 3"]


class Command(PyTree):
    """A joint velocity command and what went into it (for metrics and visualisation)."""

    dq: Float[Array, " n"]
    ee_pos: Float[Array, " 3"]
    ee_rot: Float[Array, "3 3"]
    cp_pos: Float[Array, "k 3"]
    f_ee: Float[Array, " 6"]
    f_cp: Float[Array, "k 3"]
    k_vlc: Float[Array, ""]
    closest: Float[Array, ""]  # distance from the end effector to the closest cloud point [m]


def control_command(
    params: ControlParams,
    model: RobotModel,
    q: Float[Array, " n"],
    dq: Float[Array, " n"],
    cloud: PointCloud,
    goal_pos: Float[Array, " 3"],
    goal_rot: Float[Array, "3 3"],
    fallback: Float[Array, ""],
) -> Command:
    """The joint velocity command of the paper's control law for the given method."""
    p = params
    kin = forward_kinematics(model, q)
    jac = jacobians(model, kin)
    twist = jac.ee @ dq
    xd_ee, omega = twist[:3], twist[3:]
    xd_cp = jnp.einsum("kin,n->ki", jac.cp, dq)
    goal_dir = goal_pos - kin.ee_pos
    num_obstacles = p.field.shape[1]

    # Avoidance forces of all control points in one pass (index 0: the end effector, which gets
    # neither the repulsive CF-like force nor the fallback).
    points = jnp.concatenate([kin.ee_pos[None], kin.cp_pos])
    velocities = jnp.concatenate([xd_ee[None], xd_cp])
    is_body = (jnp.arange(points.shape[0]) > 0)[:, None]
    if p.method != "cf" and cloud.rigid:  # per-obstacle field vectors, rigid obstacles
        forces = cp_forces_rigid(
            cloud, points, velocities, p.field, p.k_cf, p.d_range, p.alpha, p.beta, p.v_min
        )
    else:
        field = None if p.method == "cf" else p.field[:, cloud.obstacle_id]
        forces = cp_forces(
            cloud, points, velocities, field, p.k_cf, p.d_range, p.alpha, p.beta, p.v_min, goal_dir
        )
    if p.method == "apf":
        apf = jax.vmap(lambda x: apf_force(cloud, x, num_obstacles, p.apf_eta, p.apf_rho_0))
        f_ee_like = f_body = apf(points)
    else:
        f_ee_like = forces.cf
        f_body = forces.cf + p.k_rep * forces.repulsive
    f_body = jnp.where(fallback > 0.5, p.k_rep * forces.fallback, f_body)
    f_all = jnp.where(is_body, f_body, f_ee_like)
    f_av_ee, f_cp = f_all[0], f_all[1:]

    f_vlc = vlc_force(kin.ee_pos, xd_ee, goal_pos, p.k_p, p.k_v, p.v_max)
    # closest cloud point of the end effector (inf and no pull when the cloud is empty)
    d_min = forces.closest_distance
    found = jnp.isfinite(d_min)
    x_c = jnp.where(found, cloud.points[forces.closest_index], kin.ee_pos)
    v_c = jnp.where(found, cloud.velocities[forces.closest_index], 0.0)
    if p.method == "apf":
        w = jnp.ones((), model.dtype)
    else:
        w = priority_weight(kin.ee_pos, xd_ee, goal_pos, d_min, x_c, v_c, p.d_range, p.tau)
    kv = k_vlc(xd_ee, f_vlc, safe_norm(goal_dir), p.v_min, p.xi, w)
    f_rot = rotational_vlc_force(
        rotation_error(goal_rot, kin.ee_rot), omega, p.k_p_rot, p.k_v_rot, p.w_max
    )
    f_ee = jnp.concatenate([f_av_ee + kv * f_vlc, f_rot])

    pinv = damped_pinv(jac.ee, p.lambda_0, p.m_0)  # once, for the command and both nullspaces
    qdd_jla = joint_limit_acceleration(q, model.q_lower, model.q_upper, p.k_jla, p.jla_margin)
    qdd_jla = qdd_jla + jax.lax.cond(
        p.k_ns > 0,
        lambda: p.k_ns * nullspace_manipulability(model, q, jac.ee, pinv),
        lambda: jnp.zeros_like(q),
    )
    qdd_jla = qdd_jla + jax.lax.cond(
        p.k_posture > 0,
        lambda: p.k_posture * nullspace_posture(q, p.q_posture, jac.ee, pinv),
        lambda: jnp.zeros_like(q),
    )
    qd = joint_command(q, jac.ee, jac.cp, twist, f_ee, f_cp, qdd_jla, p.dt, pinv)
    qd = limit_command(qd, q, model.dq_max, model.q_lower, model.q_upper, p.dt)
    return Command(
        dq=qd,
        ee_pos=kin.ee_pos,
        ee_rot=kin.ee_rot,
        cp_pos=kin.cp_pos,
        f_ee=f_ee,
        f_cp=f_cp,
        k_vlc=kv,
        closest=d_min,
    )


def step_with_command(
    params: ControlParams, state: RobotState, world: World
) -> tuple[RobotState, Command]:
    """One control period: sense the cloud at t, command, integrate; also the command."""
    cloud = cloud_at(world.template, world.obstacles, state.t)
    cmd = control_command(
        params,
        world.model,
        state.q,
        state.dq,
        cloud,
        world.goal_pos,
        world.goal_rot,
        state.fallback,
    )
    new = state.replace(q=state.q + cmd.dq * params.dt, dq=cmd.dq, t=state.t + params.dt)
    return new, cmd


def step(params: ControlParams, state: RobotState, world: World) -> RobotState:
    """One control period: sense the cloud at t, command, integrate (pure, jittable)."""
    return step_with_command(params, state, world)[0]


def rollout(
    params: ControlParams, state: RobotState, world: World, num_steps: int
) -> tuple[RobotState, RobotState]:
    """``num_steps`` steps with ``lax.scan``: the final state and the stacked states."""

    def body(s, _):
        s = step(params, s, world)
        return s, s

    return jax.lax.scan(body, state, None, length=num_steps)

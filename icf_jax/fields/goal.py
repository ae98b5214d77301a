"""The attractive force: Khatib's velocity-limited controller (VLC) and the k_vlc weighting.

Translational part (unit mass, SI units):

    xd_des = (k_p / k_v) (x_goal - x),   nu = min(1, v_max / |xd_des|),
    f_vlc  = -k_v (xd - nu xd_des)

and likewise for orientation with the axis-angle error e_R of the goal rotation relative to the
current one, angular velocity w and the limit w_max. The translational part is scaled by

    k_vlc = 0  if  xd . f_vlc < 0  and  |xd| <= v_min  and  |x_goal - x| > xi,   else  w,

so the attraction never brakes the robot below v_min away from the goal. Two details the paper
leaves open: the test is ``< 0`` (the paper writes ``<= 0``), and below v_min away from the goal
an attraction that does not brake acts fully (k_vlc = 1) — otherwise a robot at rest with an
obstacle straight toward the goal (w2 = 0) could never start, against the stated intent that the
robot keeps at least v_min. w = w1 w2 w3 gives obstacle avoidance priority (Ataka et al. 2018),
from the closest obstacle point x_c within the detection range rho at distance d_min:

    w1 = 1 - exp(-sqrt(d_min) / rho)                       (close obstacle: weak attraction)
    w2 = min(1, (1 - cos angle(x_goal - x, x_c - x))^2)    (obstacle toward the goal: weak)
    w3 = 1 - exp(-t_c / tau),  t_c = d_min / max(closing speed, eps)   (our definition: an
         obstacle that will be reached soon, moving or not, weakens the attraction)

and w = 1 when no obstacle point is within rho, or when the goal is closer than the closest
obstacle point (|x_goal - x| < d_min: the straight way to the goal cannot reach the obstacle).
The second case is ours: without it w2 stalls the robot a centimetre from a goal that lies in
the direction of an obstacle 20 cm away (measured in static1-compact: k_vlc = 0.03 at 1.3 cm).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._sums import sum_last
from .circular import safe_norm, safe_unit


def vlc_force(
    x: Float[Array, " 3"],
    xd: Float[Array, " 3"],
    x_goal: Float[Array, " 3"],
    k_p: Float[Array, ""],
    k_v: Float[Array, ""],
    v_max: Float[Array, ""],
) -> Float[Array, " 3"]:
    """Velocity-limited attraction toward ``x_goal`` (also used for the rotational part)."""
    xd_des = (k_p / k_v) * (x_goal - x)
    speed = safe_norm(xd_des)
    nu = jnp.minimum(1.0, v_max / jnp.maximum(speed, 1e-12))
    return -k_v * (xd - nu * xd_des)


def rotational_vlc_force(
    rot_error: Float[Array, " 3"],
    omega: Float[Array, " 3"],
    k_p: Float[Array, ""],
    k_v: Float[Array, ""],
    w_max: Float[Array, ""],
) -> Float[Array, " 3"]:
    """VLC on orientation: ``rot_error`` is the axis-angle of goal relative to current."""
    return vlc_force(jnp.zeros_like(rot_error), omega, rot_error, k_p, k_v, w_max)


def priority_weight(
    x: Float[Array, " 3"],
    xd: Float[Array, " 3"],
    x_goal: Float[Array, " 3"],
    d_min: Float[Array, ""],
    x_closest: Float[Array, " 3"],
    v_closest: Float[Array, " 3"],
    rho: Float[Array, ""],
    tau: Float[Array, ""],
) -> Float[Array, ""]:
    """w = w1 w2 w3 (module docstring); 1 when the closest point is beyond ``rho``."""
    in_range = d_min <= rho
    dm = jnp.where(in_range, d_min, rho)
    w1 = 1.0 - jnp.exp(-jnp.sqrt(jnp.maximum(dm, 0.0)) / rho)
    cos = sum_last(safe_unit(x_goal - x) * safe_unit(x_closest - x))
    w2 = jnp.minimum(1.0, (1.0 - cos) ** 2)
    closing = sum_last((xd - v_closest) * safe_unit(x_closest - x))
    t_contact = dm / jnp.maximum(closing, 1e-6)
    w3 = 1.0 - jnp.exp(-t_contact / tau)
    goal_first = safe_norm(x_goal - x) < d_min
    return jnp.where(in_range & ~goal_first, w1 * w2 * w3, 1.0)


def k_vlc(
    xd: Float[Array, " 3"],
    f_vlc: Float[Array, " 3"],
    goal_distance: Float[Array, ""],
    v_min: Float[Array, ""],
    xi: Float[Array, ""],
    w: Float[Array, ""],
) -> Float[Array, ""]:
    """The paper's scaling of the attractive force (module docstring)."""
    slow_far = (safe_norm(xd) <= v_min) & (goal_distance > xi)
    braking = sum_last(xd * f_vlc) < 0.0
    return jnp.where(slow_far, jnp.where(braking, 0.0, 1.0), w)

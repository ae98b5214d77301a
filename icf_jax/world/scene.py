"""`World`: the jitted core's view of a scenario (robot model, cloud template, obstacles, goal),
and :func:`build_world`, which makes it from a host-side :class:`Scenario`.

Two kinds of cloud: a *template* posed at every step (:func:`cloud_at`; moving primitives), or a
*fixed* cloud (``World.cloud``; a static scene, or a sensor frame the host loop swaps in) with a
:class:`CloudIndex` for range culling (``World.index``), so each control point touches only the
points near it. :func:`scene_cloud` gives the cloud at time t either way.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._pytree import PyTree
from ..robot.model import RobotModel
from .cloud import CloudTemplate, PointCloud, cloud_at, cloud_template
from .distance_map import DistanceMap
from .neighbours import CloudIndex, build_index, fitted, robot_grid
from .primitives import ObstacleSet, stack_obstacles
from .scenarios import Scenario


class World(PyTree):
    """What a step needs besides parameters and state: robot, obstacles, cloud template, goal."""

    model: RobotModel
    template: CloudTemplate
    obstacles: ObstacleSet
    goal_pos: Float[Array, " 3"]
    goal_rot: Float[Array, "3 3"]
    cloud: PointCloud | None = None  # a fixed cloud used instead of the template (static scenes)
    index: CloudIndex | None = None  # its range-culling index
    # a sensed distance map: if given, the agents' clearance cost and the global planner use it
    # instead of ``obstacles`` (a sensor's frames: nothing but the cameras then)
    distance: DistanceMap | None = None


def scene_cloud(world: World, t: Float[Array, ""]) -> PointCloud:
    """The cloud the robot senses at time ``t`` [s]: the fixed cloud, or the template posed."""
    if world.cloud is not None:
        return world.cloud
    return cloud_at(world.template, world.obstacles, t)


# A static scene whose cloud has more points than this is range-culled by default: below it the
# all-points forces are as fast (measured in scripts/bench_control.py).
CULL_MIN_POINTS = 2048


def build_world(
    scenario: Scenario,
    spacing: float = 0.03,
    capacity: int | None = None,
    cull: bool | None = None,
) -> World:
    """The jitted core's view of a scenario: model, cloud template, obstacle set, goal.

    ``spacing`` [m] is the surface sampling of the obstacles; the cloud capacity, unless given,
    is the template's slots rounded up (:func:`~icf_jax.world.cloud.cloud_capacity`) and the
    obstacle capacity a
    block of rows (:func:`~icf_jax.world.primitives.obstacle_capacity`), so similar scenes
    share compilations. ``cull``: give the world a fixed cloud and its range-culling index (only for
    scenes whose obstacles are all static); by default when the scene is static and its cloud
    has more than ``CULL_MIN_POINTS`` points.
    """
    model = scenario.robot.model()
    template = cloud_template(scenario.obstacles, spacing, capacity, model.dtype)
    obstacles = stack_obstacles(scenario.obstacles)
    world = World(
        model=model,
        template=template,
        obstacles=obstacles,
        goal_pos=jnp.asarray(scenario.goal_pos, model.dtype),
        goal_rot=jnp.asarray(scenario.goal_rot, model.dtype),
    )
    static = all(ob.motion.kind == "static" for ob in scenario.obstacles)
    if cull is None:
        cull = static and int(template.valid.sum()) > CULL_MIN_POINTS
    if not cull:
        return world
    if not static:
        moving = [
            ob.name or str(i)
            for i, ob in enumerate(scenario.obstacles)
            if ob.motion.kind != "static"
        ]
        raise ValueError(f"range culling needs a static scene; obstacles {moving} move")
    still = cloud_at(template, obstacles, 0.0).replace(still=True)
    return with_fixed_cloud(world, still)


def with_fixed_cloud(
    world: World, cloud: PointCloud, radius: float = 0.25, max_candidates: int | None = None
) -> World:
    """``world`` sensing the fixed ``cloud`` through a range-culling index of query ``radius``
    [m] (at least the controllers' d_range): e.g. a static scene, or each new sensor frame.

    ``max_candidates``: the per-control-point budget; by default the cloud's own bound
    (:func:`fitted`: no list can overflow). Give a number to keep one shape across clouds (a
    sensor's frames); overflows are then counted (``Command.overflow``)."""
    grid = robot_grid(world.model, radius, max_candidates=max_candidates or 2048)
    index = build_index(cloud, grid)
    if max_candidates is None:
        index = fitted(index)
    return world.replace(cloud=cloud, index=index)

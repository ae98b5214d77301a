"""`World`: the jitted core's view of a scenario (robot model, cloud template, obstacles, goal),
and :func:`build_world`, which makes it from a host-side :class:`Scenario`."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._pytree import PyTree
from ..robot.model import RobotModel
from .cloud import CloudTemplate, cloud_template, sample_surface
from .primitives import ObstacleSet, stack_obstacles
from .scenarios import Scenario


class World(PyTree):
    """What a step needs besides parameters and state: robot, obstacles, cloud template, goal."""

    model: RobotModel
    template: CloudTemplate
    obstacles: ObstacleSet
    goal_pos: Float[Array, " 3"]
    goal_rot: Float[Array, "3 3"]


def build_world(scenario: Scenario, spacing: float = 0.03, capacity: int | None = None) -> World:
    """The jitted core's view of a scenario: model, cloud template, obstacle set, goal.

    ``spacing`` [m] is the surface sampling of the obstacles; the cloud capacity is rounded up to
    a multiple of 512 unless given, so similar scenes share compilations.
    """
    model = scenario.robot.model()
    if capacity is None:
        count = sum(len(sample_surface(ob, spacing)[0]) for ob in scenario.obstacles)
        capacity = max(512, -(-count // 512) * 512)
    template = cloud_template(scenario.obstacles, spacing, capacity, dtype=model.dtype)
    obstacles = stack_obstacles(scenario.obstacles, capacity=max(1, len(scenario.obstacles)))
    return World(
        model=model,
        template=template,
        obstacles=obstacles,
        goal_pos=jnp.asarray(scenario.goal_pos, model.dtype),
        goal_rot=jnp.asarray(scenario.goal_rot, model.dtype),
    )

"""The MuJoCo scene of robot + obstacles, and the judge: exact robot-obstacle clearance by MuJoCo,
independent of the planner's cloud. The global planner's validity checker and the scenario
generator use the same scene (its public geom accessors).

A MuJoCo model of the robot plus one mocap body per obstacle (so obstacles can move) is compiled
from the robot's MjSpec. :meth:`Judge.clearance` sets the joint positions and the obstacle
positions at time t, runs ``mj_kinematics`` and returns the minimum signed distance between any
robot collision geom and any obstacle geom from ``mj_geomDistance`` (negative: penetration).
Pairs are queried in order of a lower bound (centre distance minus bounding radii) and the
search stops once no remaining pair can be closer, so the result is the exact minimum.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from ..robot.source import RobotSource
from .obstacles import Obstacle
from .shapes import SHAPES

_FAR = 10.0  # m; distances beyond this are reported as this


@dataclasses.dataclass(frozen=True)
class Clearance:
    """Minimum signed distance [m] between robot and obstacles, and the closest pair."""

    distance: float
    robot_geom: str
    obstacle: str

    @property
    def colliding(self) -> bool:
        return self.distance < 0.0


class Judge:
    """Exact collision checking of one robot among fixed-shape (possibly moving) obstacles."""

    def __init__(self, robot: RobotSource, obstacles: Sequence[Obstacle]):
        spec = robot.mjspec()
        self.obstacles = tuple(obstacles)
        add_obstacles(spec, self.obstacles)
        self.mj = spec.compile()
        # geom ids of the obstacles (one each, in order) and of the robot's colliding geoms
        self.data = mujoco.MjData(self.mj)
        obstacle_bodies = {self.mj.body(f"obstacle_{i}").id for i in range(len(self.obstacles))}
        geom_body = self.mj.geom_bodyid
        self.obstacle_geoms = np.array(
            [g for g in range(self.mj.ngeom) if geom_body[g] in obstacle_bodies], dtype=int
        )
        if len(self.obstacle_geoms) != len(self.obstacles):
            raise RuntimeError(
                f"judge model kept {len(self.obstacle_geoms)} of {len(self.obstacles)} "
                "obstacle geoms"
            )
        self.robot_geoms = np.array(
            [
                g
                for g in range(self.mj.ngeom)
                if geom_body[g] not in obstacle_bodies
                and (self.mj.geom_contype[g] or self.mj.geom_conaffinity[g])
            ],
            dtype=int,
        )
        self._mocap = np.array(
            [self.mj.body_mocapid[self.mj.body(f"obstacle_{i}").id] for i in range(len(obstacles))],
            dtype=int,
        )
        self._nq = self.mj.nq

    def set_state(self, q: ArrayLike, t: float = 0.0) -> None:
        """Pose the robot at ``q`` and the obstacles at time ``t`` [s]; runs mj_kinematics."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self._nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint vector must be {self._nq} finite values, got {q.tolist()}")
        self.data.qpos[:] = q
        for i, ob in enumerate(self.obstacles):
            self.data.mocap_pos[self._mocap[i]] = ob.position_at(t)
        mujoco.mj_kinematics(self.mj, self.data)

    def clearance(self, q: ArrayLike, t: float = 0.0) -> Clearance:
        """Minimum signed distance between robot and obstacles at ``q`` and time ``t``."""
        self.set_state(q, t)
        if len(self.obstacle_geoms) == 0:
            return Clearance(_FAR, "", "")
        m, d = self.mj, self.data
        rg, og = self.robot_geoms, self.obstacle_geoms
        centre = np.linalg.norm(d.geom_xpos[rg][:, None] - d.geom_xpos[og][None], axis=-1)
        bound = centre - m.geom_rbound[rg][:, None] - m.geom_rbound[og][None]
        best, pair = _FAR, (0, 0)
        for flat in np.argsort(bound, axis=None):
            i, j = np.unravel_index(flat, bound.shape)
            if bound[i, j] >= best:
                break
            dist = mujoco.mj_geomDistance(m, d, int(rg[i]), int(og[j]), _FAR, None)
            if dist < best:
                best, pair = dist, (int(rg[i]), int(og[j]))
        return Clearance(float(best), self._geom_name(pair[0]), self._geom_name(pair[1]))

    def _geom_name(self, g: int) -> str:
        """The geom's name, or '<body>/geom<k>' (k-th geom of its body) for unnamed geoms."""
        name = mujoco.mj_id2name(self.mj, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name:
            return name
        body = int(self.mj.geom_bodyid[g])
        k = g - int(self.mj.body_geomadr[body])
        return f"{mujoco.mj_id2name(self.mj, mujoco.mjtObj.mjOBJ_BODY, body)}/geom{k}"

    def robot_geom_spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """World centres and radii of the robot's sphere geoms at the last :meth:`set_state`."""
        sph = [
            g
            for g in self.robot_geoms
            if int(self.mj.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_SPHERE)
        ]
        return self.data.geom_xpos[sph].copy(), self.mj.geom_size[sph, 0].copy()


def add_obstacles(spec: mujoco.MjSpec, obstacles: Sequence[Obstacle]) -> list[str]:
    """One mocap body ``obstacle_i`` with one geom per obstacle (so obstacles can move); the
    body names, in order."""
    names = []
    for i, ob in enumerate(obstacles):
        body = spec.worldbody.add_body(
            name=f"obstacle_{i}", mocap=True, pos=list(ob.pos), quat=list(ob.quat)
        )
        size = np.zeros(3)
        size[: len(ob.size)] = ob.size
        body.add_geom(
            name=f"obstacle_{i}_{ob.name}" if ob.name else f"obstacle_{i}",
            type=getattr(mujoco.mjtGeom, SHAPES[ob.shape].mj_geom),
            size=size,
            # Not 0/0: URDF compilation discards geoms that collide with nothing as "visual".
            contype=0,
            conaffinity=1,
            rgba=[0.8, 0.3, 0.3, 0.6],
        )
        names.append(f"obstacle_{i}")
    return names


def obstacle_spec(obstacles: Sequence[Obstacle]) -> tuple[mujoco.MjSpec, list[str]]:
    """A MuJoCo scene of the obstacles alone (no robot: e.g. for a camera's rays) and the names
    of their mocap bodies."""
    spec = mujoco.MjSpec()
    return spec, add_obstacles(spec, obstacles)


LIMIT_TOLERANCE = 1e-6  # rad: a configuration this far past a joint limit is still inside


def check_endpoints(
    name: str, robot: RobotSource, obstacles: Sequence[Obstacle], q_start, q_goal
) -> None:
    """Raise ``ValueError`` (one line naming the joint or the colliding pair) if the start or the
    goal configuration is outside the robot's joint ranges or in collision at t = 0: such a
    problem is bad input, not a failure of the method that would be run on it."""
    judge = Judge(robot, obstacles)
    m = judge.mj
    for label, given in (("start", q_start), ("goal", q_goal)):
        q = np.asarray(given, dtype=np.float64)
        if q.shape != (m.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name}: {label} configuration: expected {m.nq} finite angles")
        for j in range(m.njnt):
            if not m.jnt_limited[j]:
                continue
            lo, hi = m.jnt_range[j]
            v = q[m.jnt_qposadr[j]]
            if not lo - LIMIT_TOLERANCE <= v <= hi + LIMIT_TOLERANCE:
                joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint {j}"
                raise ValueError(
                    f"{name}: {label} configuration puts {joint} at {v:.4f} rad, outside its "
                    f"range [{lo:.4f}, {hi:.4f}]"
                )
        c = judge.clearance(q, 0.0)
        if c.colliding:
            raise ValueError(
                f"{name}: {label} configuration collides: {c.robot_geom} with {c.obstacle} "
                f"({-c.distance * 1e3:.1f} mm deep)"
            )

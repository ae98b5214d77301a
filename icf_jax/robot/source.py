"""Where a robot model comes from, without JAX: a :class:`RobotSource` (file, sites, sphere cover,
home), the MJCF/URDF loaders, and the embedded robots (Franka Panda, UR5e) by name.

Host side only (MuJoCo and NumPy), so the OMPL worker process can use it without importing JAX;
the JAX :class:`~icf_jax.robot.model.RobotModel` is built from the compiled ``mujoco.MjModel``.
"""

from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:
    from .model import RobotModel

EE_SITE = "ee"
CP_PREFIX = "cp_"
VELOCITY_LIMITS_NUMERIC = "icf_velocity_limits"


class RobotModelError(ValueError):
    """A robot model that icf_jax cannot use; the message names the problem."""


def load_mjmodel(
    path: str | os.PathLike[str],
    *,
    sites: Mapping[str, tuple[str, Sequence[float]]] | None = None,
) -> mujoco.MjModel:
    """Compile an MJCF or URDF file into a ``mujoco.MjModel``.

    ``sites`` adds sites before compiling, ``{name: (body name, position in the body frame)}``,
    e.g. the ``ee`` site and ``cp_*`` control points for a URDF, which has no sites. For a URDF,
    joint velocity limits are read from ``<limit velocity="...">``.
    """
    path = os.fspath(path)
    spec = load_mjspec(path, sites=sites)
    try:
        return spec.compile()
    except ValueError as err:
        raise RobotModelError(f"cannot compile robot model {path!r}: {err}") from None


def load_mjspec(
    path: str | os.PathLike[str],
    *,
    sites: Mapping[str, tuple[str, Sequence[float]]] | None = None,
) -> mujoco.MjSpec:
    """The editable ``mujoco.MjSpec`` of :func:`load_mjmodel` (before compiling)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"robot model file not found: {path!r}")
    try:
        spec = mujoco.MjSpec.from_file(path)
    except ValueError as err:
        raise RobotModelError(f"cannot parse robot model {path!r}: {err}") from None
    body_names = [b.name for b in spec.bodies]
    for site_name, (body_name, site_pos) in (sites or {}).items():
        body = spec.body(body_name)
        if body is None:
            raise RobotModelError(
                f"cannot add site '{site_name}' to {path!r}: no body '{body_name}' "
                f"(bodies: {body_names})"
            )
        pos = np.asarray(site_pos, dtype=np.float64)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise RobotModelError(
                f"site '{site_name}': position {pos.tolist()} is not 3 finite values [m]"
            )
        body.add_site(name=site_name, pos=pos)
    if path.lower().endswith(".urdf"):
        limits = _urdf_velocity_limits(path)
        if limits is not None:
            numeric = spec.add_numeric()
            numeric.name = VELOCITY_LIMITS_NUMERIC
            numeric.data = limits
    return spec


def _urdf_velocity_limits(path: str) -> list[float] | None:
    """Velocity limits of the movable URDF joints, in file order (MuJoCo's order), if all set."""
    root = ET.parse(path).getroot()
    limits = []
    for joint in root.iter("joint"):
        if joint.get("type") in ("revolute", "continuous", "prismatic"):
            limit = joint.find("limit")
            if limit is None or limit.get("velocity") is None:
                return None
            limits.append(float(limit.get("velocity")))  # type: ignore[arg-type]
    return limits


_PANDA_HOME = (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4)
PANDA_HOME = np.array(_PANDA_HOME)
"""Franka's "ready" configuration [rad]."""


@dataclasses.dataclass(frozen=True)
class RobotSource:
    """Where a robot comes from: a model file and the sites to add (for files without them)."""

    path: str
    sites: tuple[tuple[str, tuple[str, tuple[float, float, float]]], ...] = ()
    # collision spheres generated from the file's other collision geoms at this tolerance [m]
    # (robot.spheres.cover_spec), for files written without spheres; None: the file's spheres
    cover: float | None = None
    home: tuple[float, ...] = ()  # a rest configuration [rad], the IK seed; () = all zeros

    def home_q(self, num_joints: int) -> np.ndarray:
        """``home`` as an array of ``num_joints`` [rad] (zeros when not given)."""
        if not self.home:
            return np.zeros(num_joints)
        if len(self.home) != num_joints:
            raise RobotModelError(
                f"home {list(self.home)} has {len(self.home)} values; the robot has "
                f"{num_joints} joints"
            )
        return np.asarray(self.home, dtype=np.float64)

    def mjspec(self) -> mujoco.MjSpec:
        spec = load_mjspec(self.path, sites=dict(self.sites))
        if self.cover is not None:
            from .spheres import cover_spec

            cover_spec(spec, self.cover)
        return spec

    def mjmodel(self) -> mujoco.MjModel:
        if self.cover is None:
            return load_mjmodel(self.path, sites=dict(self.sites))
        try:
            return self.mjspec().compile()
        except ValueError as err:
            raise RobotModelError(f"cannot compile robot model {self.path!r}: {err}") from None

    def model(self, dtype=None) -> RobotModel:
        """The JAX model (float32 unless ``dtype`` is given)."""
        import jax.numpy as jnp

        from .model import RobotModel

        return RobotModel.from_mjmodel(self.mjmodel(), dtype=dtype or jnp.float32)


# End effector and control points for the MotionBenchMaker Panda URDF
# (../shared/data/panda_mbm/panda_spherized.urdf), which uses the embedded model's link frames:
# the grasp target is 0.105 m beyond the hand, the hand 0.107 m beyond link7. cp_link7 sits in
# the offset bulge of link 7 (its spheres at x, y = 0.02-0.06 m, z = 0.08 m): without it nothing
# pushed that part away, and it grazed the cans of bookshelf problems (2026-12-14, results.md).
MBM_PANDA_SITES: tuple[tuple[str, tuple[str, tuple[float, float, float]]], ...] = (
    ("ee", ("panda_grasptarget", (0.0, 0.0, 0.0))),
    ("cp_elbow", ("panda_link4", (0.0, 0.0, 0.0))),
    ("cp_forearm", ("panda_link5", (0.0, 0.07, -0.12))),
    ("cp_wrist", ("panda_link6", (0.08, 0.01, 0.0))),
    ("cp_link7", ("panda_link7", (0.04, 0.04, 0.08))),
    ("cp_hand", ("panda_hand", (0.0, 0.0, 0.03))),
)


def mbm_panda(urdf_path: str | os.PathLike[str]) -> RobotSource:
    """The MotionBenchMaker Panda (a spherized URDF) with the icf_jax sites added."""
    return RobotSource(os.fspath(urdf_path), MBM_PANDA_SITES, home=_PANDA_HOME)


def panda_source() -> RobotSource:
    """The embedded Franka Panda as a :class:`RobotSource`."""
    return RobotSource(panda_path(), home=_PANDA_HOME)


# The UR5e's rest configuration [rad]: the base turned to face +x (where the scenarios put
# their goals), elbow up, the tool pointing down; and its sphere-cover tolerance [m]
UR5E_HOME = (np.pi, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0)
UR5E_COVER = 0.01


def ur5e_source() -> RobotSource:
    """The embedded UR5e (docs/robot.md) as a :class:`RobotSource`; its collision spheres are
    generated from its capsules at load time (``cover``)."""
    path = str(resources.files("icf_jax.robot") / "assets" / "ur5e.xml")
    return RobotSource(path, cover=UR5E_COVER, home=UR5E_HOME)


ROBOTS = {"panda": panda_source, "ur5e": ur5e_source}


def robot_source(name: str) -> RobotSource:
    """A named embedded robot (``ROBOTS``); a one-line error naming the choices otherwise."""
    if name not in ROBOTS:
        raise RobotModelError(f"unknown robot {name!r}; expected one of {sorted(ROBOTS)}")
    return ROBOTS[name]()


def panda_path() -> str:
    """Path of the embedded Franka Panda MJCF (see docs/robot.md)."""
    return str(resources.files("icf_jax.robot") / "assets" / "panda.xml")


def panda_mjmodel() -> mujoco.MjModel:
    """The embedded Franka Panda as a ``mujoco.MjModel``."""
    return load_mjmodel(panda_path())

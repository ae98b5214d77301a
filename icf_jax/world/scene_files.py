"""Scenarios from files, wherever a scenario name is accepted (``icf run``, ``icf viz``).

Two formats, told apart by their content:

- a **MotionBenchMaker / MoveIt planning scene** (``world.collision_objects``; ``world/mbm.py``)
  with its request: ``requestNNNN.yaml`` beside ``sceneNNNN.yaml`` unless given. The robot is
  the MotionBenchMaker Panda, its URDF given or found beside or above the file
  (:func:`~icf_jax.world.mbm.default_mbm_urdf`); success is judged as the robometrics evaluator
  does (position within 1 cm, orientation reported);
- an **icf_jax scenario file** (``format: icf-scenario/1``), documented in docs/scenarios.md
  ("Scenario files"), with an example in ``examples/pillars.yaml``: the robot, the start and goal
  configurations, the time limit and the obstacles as :class:`~icf_jax.world.primitives.Obstacle`
  fields (a primitive's ``shape``, ``size``, ``pos``, optional ``quat`` (w, x, y, z), ``motion``
  and ``name``).

Every error is a :class:`SceneFileError` naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..robot.source import mbm_panda, panda_source, robot_source
from .mbm import MBMError, default_mbm_urdf, load_mbm_problem
from .mujoco_scene import check_endpoints
from .obstacles import Motion, Obstacle, ObstacleError
from .retarget import for_robot
from .scenarios import SCENARIOS, Scenario, load_scenario, make_scenario

FORMAT = "icf-scenario/1"
_TOP_KEYS = {"format", "name", "description", "robot", "q_start", "q_goal", "time_limit"}
_OBSTACLE_KEYS = {"shape", "size", "pos", "quat", "motion", "name"}


class SceneFileError(ValueError):
    """A scene or scenario file that cannot be used; the message names the file and field."""


def resolve_scenario(
    spec: str,
    urdf: str | os.PathLike[str] | None = None,
    request: str | None = None,
    robot: str | None = None,
) -> Scenario:
    """A named scenario (``SCENARIOS``) or one read from the YAML file ``spec``.

    ``urdf``/``request``: the robot URDF and request file of a MotionBenchMaker scene (found
    beside the scene by default). ``robot``: an embedded robot's name (``robot.model.ROBOTS``)
    to pose the scenario for (:func:`~icf_jax.world.retarget.for_robot`)."""
    if spec in SCENARIOS:
        scenario = load_scenario(spec)
    else:
        path = Path(spec)
        if path.suffix not in (".yaml", ".yml"):
            raise SceneFileError(
                f"unknown scenario {spec!r}; expected one of {sorted(SCENARIOS)} or a .yaml "
                "scene file"
            )
        scenario = load_scenario_file(path, urdf=urdf, request=request)
    return scenario if robot is None else for_robot(scenario, robot_source(robot))


def load_scenario_file(
    path: str | os.PathLike[str],
    urdf: str | os.PathLike[str] | None = None,
    request: str | os.PathLike[str] | None = None,
) -> Scenario:
    """The scenario of a MotionBenchMaker scene file or of an icf_jax scenario file."""
    path = Path(path)
    if not path.is_file():
        raise SceneFileError(f"{path}: scene file not found")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise SceneFileError(f"{path}: malformed YAML: {err}") from None
    if isinstance(doc, dict) and doc.get("format") == FORMAT:
        scenario = _icf_scenario(path, doc)
    elif isinstance(doc, dict) and "world" in doc:
        scenario = _mbm_scene(path, urdf, request)
    else:
        raise SceneFileError(
            f"{path}: neither a MoveIt planning scene (no 'world' key) nor an icf_jax scenario "
            f"file ('format: {FORMAT}')"
        )
    return dataclasses.replace(scenario, source=str(path.resolve()))


def _mbm_scene(path: Path, urdf, request) -> Scenario:
    if request is None:
        if "scene" not in path.name:
            raise SceneFileError(
                f"{path}: give the request file (its name has no 'scene' to replace by 'request')"
            )
        request = path.with_name(path.name.replace("scene", "request", 1))
    if not Path(request).is_file():
        raise SceneFileError(f"{path}: request file {request} not found; give it")
    try:
        urdf = Path(urdf) if urdf is not None else default_mbm_urdf(path.parent)
    except FileNotFoundError as err:
        raise SceneFileError(str(err)) from None
    if not urdf.is_file():
        raise SceneFileError(f"robot URDF {urdf} not found")
    try:
        return load_mbm_problem(path, request, mbm_panda(urdf))
    except MBMError as err:
        raise SceneFileError(str(err)) from None


def _numbers(doc: dict, key: str, n: int | None, path: Path) -> np.ndarray:
    value = doc.get(key)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.full(0, np.nan)
    if arr.ndim != 1 or (n is not None and arr.shape != (n,)) or not np.all(np.isfinite(arr)):
        want = f"{n} finite numbers" if n is not None else "a list of finite numbers"
        raise SceneFileError(f"{path}: {key}: expected {want}, got {value!r}")
    return arr


def _icf_scenario(path: Path, doc: dict[str, Any]) -> Scenario:
    unknown = set(doc) - _TOP_KEYS - {"obstacles"}
    if unknown:
        raise SceneFileError(f"{path}: unknown keys {sorted(unknown)}; known: {sorted(_TOP_KEYS)}")
    robot_spec = doc.get("robot", "panda")
    if robot_spec == "panda":
        robot = panda_source()
    elif isinstance(robot_spec, dict) and set(robot_spec) == {"mbm_urdf"}:
        urdf = (path.parent / str(robot_spec["mbm_urdf"])).resolve()
        if not urdf.is_file():
            raise SceneFileError(f"{path}: robot.mbm_urdf: {urdf} not found")
        robot = mbm_panda(urdf)
    else:
        raise SceneFileError(
            f"{path}: robot: expected 'panda' or {{mbm_urdf: PATH}}, got {robot_spec!r}"
        )
    num_joints = robot.mjmodel().nq
    q_start = _numbers(doc, "q_start", num_joints, path)
    q_goal = _numbers(doc, "q_goal", num_joints, path)
    time_limit = doc.get("time_limit", 60.0)
    if not isinstance(time_limit, (int, float)) or not 0 < time_limit < 1e6:
        raise SceneFileError(
            f"{path}: time_limit: expected seconds in (0, 1e6), got {time_limit!r}"
        )
    items = doc.get("obstacles", [])
    if not isinstance(items, list):
        raise SceneFileError(f"{path}: obstacles: expected a list, got {type(items).__name__}")
    obstacles = tuple(_obstacle(path, i, item) for i, item in enumerate(items))
    try:
        check_endpoints(str(path), robot, obstacles, q_start, q_goal)
    except ValueError as err:
        raise SceneFileError(str(err)) from None
    return make_scenario(
        str(doc.get("name", path.stem)),
        str(doc.get("description", f"scenario file {path}")),
        q_start,
        q_goal,
        obstacles,
        robot=robot,
        time_limit=float(time_limit),
    )


def _obstacle(path: Path, i: int, item: Any) -> Obstacle:
    where = f"{path}: obstacles[{i}]"
    if not isinstance(item, dict):
        raise SceneFileError(f"{where}: expected a mapping, got {item!r}")
    unknown = set(item) - _OBSTACLE_KEYS
    if unknown:
        raise SceneFileError(
            f"{where}: unknown keys {sorted(unknown)}; known: {sorted(_OBSTACLE_KEYS)}"
        )
    try:
        motion = item.get("motion", {})
        if not isinstance(motion, dict):
            raise SceneFileError(f"{where}.motion: expected a mapping, got {motion!r}")
        fields: dict[str, Any] = {
            k: tuple(map(tuple, v))
            if k == "positions"
            else (tuple(v) if isinstance(v, list) else v)
            for k, v in motion.items()
        }
        return Obstacle(
            shape=str(item.get("shape")),
            size=tuple(float(v) for v in item.get("size", ())),
            pos=tuple(float(v) for v in item.get("pos", ())),  # type: ignore[arg-type]
            quat=tuple(float(v) for v in item.get("quat", (1.0, 0.0, 0.0, 0.0))),  # type: ignore[arg-type]
            motion=Motion(**fields),
            name=str(item.get("name", f"obstacle{i}")),
        )
    except ObstacleError as err:
        raise SceneFileError(f"{where}: {err}") from None
    except (TypeError, ValueError) as err:
        raise SceneFileError(f"{where}: {err}") from None

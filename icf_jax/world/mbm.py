"""MotionBenchMaker problems: MoveIt planning-scene and request YAML files as scenarios.

``sceneNNNN.yaml`` holds ``world.collision_objects``, each with ``primitives`` (``type`` box,
cylinder or sphere with MoveIt ``dimensions``: box full edge lengths ``[x, y, z]``, cylinder
``[height, radius]``, sphere ``[radius]``) and matching ``primitive_poses`` (``position``,
``orientation`` as ``[x, y, z, w]``) in the world frame. ``requestNNNN.yaml`` holds the start
joint state and a joint-space goal; the goal pose is the forward kinematics of the goal
configuration. Every problem of the set uses the MotionBenchMaker Panda (``mbm_panda``).
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..robot.source import RobotSource
from .mujoco_scene import check_endpoints
from .obstacles import Obstacle, ObstacleError
from .scenarios import Scenario, make_scenario

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_MBM_URDF = "panda_mbm/panda_spherized.urdf"  # under the shared data folder


class MBMError(ValueError):
    """A MotionBenchMaker file that cannot be read; the message names the file and field."""


def _load_yaml(path: Path) -> Any:
    try:
        with open(path) as f:
            return yaml.safe_load(f)
    except FileNotFoundError:
        raise MBMError(f"{path}: file not found") from None
    except yaml.YAMLError as err:
        raise MBMError(f"{path}: malformed YAML: {err}") from None


def _get(node: Any, key: str | int, path: Path, where: str) -> Any:
    try:
        return node[key]
    except (KeyError, IndexError, TypeError):
        raise MBMError(f"{path}: missing field {where}") from None


def _numbers(value: Any, n: int, path: Path, where: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise MBMError(f"{path}: {where} must be a list of {n} numbers, got {value!r}")
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise MBMError(f"{path}: {where} must be numbers, got {value!r}") from None
    if not all(math.isfinite(v) for v in out):
        raise MBMError(f"{path}: {where} contains NaN or inf: {value!r}")
    return out


_DIMS = {"box": 3, "cylinder": 2, "sphere": 1}


def load_scene(path: str | os.PathLike[str]) -> tuple[Obstacle, ...]:
    """The obstacles of a MoveIt planning scene (one per primitive, named ``id`` or ``id_k``)."""
    path = Path(path)
    doc = _load_yaml(path)
    objects = _get(
        _get(doc, "world", path, "world"), "collision_objects", path, "world.collision_objects"
    )
    if not isinstance(objects, list):
        raise MBMError(f"{path}: world.collision_objects must be a list")
    obstacles = []
    for i, obj in enumerate(objects):
        base = f"world.collision_objects[{i}]"
        name = str(obj.get("id", f"object{i}")) if isinstance(obj, dict) else f"object{i}"
        prims = _get(obj, "primitives", path, f"{base}.primitives")
        poses = _get(obj, "primitive_poses", path, f"{base}.primitive_poses")
        if not isinstance(prims, list) or not isinstance(poses, list) or len(prims) != len(poses):
            raise MBMError(
                f"{path}: {base}: primitives and primitive_poses must be lists of equal length"
            )
        for k, (prim, pose) in enumerate(zip(prims, poses, strict=True)):
            where = f"{base}.primitives[{k}]"
            kind = _get(prim, "type", path, f"{where}.type")
            if kind not in _DIMS:
                raise MBMError(
                    f"{path}: {where}.type: unknown primitive type {kind!r}; expected one of "
                    f"{sorted(_DIMS)}"
                )
            dims = _numbers(
                _get(prim, "dimensions", path, f"{where}.dimensions"),
                _DIMS[kind],
                path,
                f"{where}.dimensions",
            )
            if any(d <= 0 for d in dims):
                raise MBMError(f"{path}: {where}.dimensions must be positive, got {dims}")
            pwhere = f"{base}.primitive_poses[{k}]"
            pos = _numbers(
                _get(pose, "position", path, f"{pwhere}.position"), 3, path, f"{pwhere}.position"
            )
            x, y, z, w = _numbers(
                _get(pose, "orientation", path, f"{pwhere}.orientation"),
                4,
                path,
                f"{pwhere}.orientation",
            )
            norm = math.sqrt(x * x + y * y + z * z + w * w)
            if norm < 1e-9:
                raise MBMError(f"{path}: {pwhere}.orientation is a zero quaternion")
            if kind == "box":
                size: tuple[float, ...] = tuple(d / 2 for d in dims)
            elif kind == "cylinder":
                size = (dims[1], dims[0] / 2)
            else:
                size = (dims[0],)
            label = name if len(prims) == 1 else f"{name}_{k}"
            try:
                quat = (w / norm, x / norm, y / norm, z / norm)
                obstacles.append(Obstacle(kind, size, (pos[0], pos[1], pos[2]), quat, name=label))
            except ObstacleError as err:
                raise MBMError(f"{path}: {where}: {err}") from None
    return tuple(obstacles)


def load_request(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal joint positions (panda_joint1..7) of a MoveIt motion-plan request."""
    path = Path(path)
    doc = _load_yaml(path)
    js = _get(
        _get(doc, "start_state", path, "start_state"),
        "joint_state",
        path,
        "start_state.joint_state",
    )
    names = _get(js, "name", path, "start_state.joint_state.name")
    positions = _get(js, "position", path, "start_state.joint_state.position")
    if not isinstance(names, list) or not isinstance(positions, list):
        raise MBMError(f"{path}: start_state.joint_state name and position must be lists")
    values = _numbers(positions, len(names), path, "start_state.joint_state.position")
    start_map = dict(zip(names, values, strict=True))
    constraints = _get(
        _get(
            _get(doc, "goal_constraints", path, "goal_constraints"), 0, path, "goal_constraints[0]"
        ),
        "joint_constraints",
        path,
        "goal_constraints[0].joint_constraints",
    )
    goal_map = {}
    for i, c in enumerate(constraints):
        where = f"goal_constraints[0].joint_constraints[{i}]"
        goal_map[_get(c, "joint_name", path, f"{where}.joint_name")] = _numbers(
            [_get(c, "position", path, f"{where}.position")], 1, path, f"{where}.position"
        )[0]
    for label, mapping in (("start_state.joint_state", start_map), ("goal_constraints", goal_map)):
        missing = [j for j in ARM_JOINTS if j not in mapping]
        if missing:
            raise MBMError(f"{path}: {label} lacks joints {missing}")
    return (
        np.array([start_map[j] for j in ARM_JOINTS]),
        np.array([goal_map[j] for j in ARM_JOINTS]),
    )


def load_mbm_problem(
    scene: str | os.PathLike[str], request: str | os.PathLike[str], robot: RobotSource
) -> Scenario:
    """A scenario from a scene/request pair; the goal pose is FK of the goal configuration."""
    q_start, q_goal = load_request(request)
    obstacles = load_scene(scene)
    try:
        check_endpoints(f"{request}", robot, obstacles, q_start, q_goal)
    except ValueError as err:
        raise MBMError(str(err)) from None
    scenario = make_scenario(
        f"{Path(scene).parent.name}/{Path(scene).stem}",
        f"MotionBenchMaker problem {scene}",
        q_start,
        q_goal,
        obstacles,
        robot=robot,
    )
    # success as the robometrics evaluator judges it (cuRobo, MpiNets): position within 1 cm, no
    # collision, no joint-limit violation; the orientation error is reported, not required
    return dataclasses.replace(scenario, rotation_tolerance=math.inf)


def mbm_problem_files(folder: str | os.PathLike[str]) -> list[tuple[Path, Path]]:
    """The (scene, request) pairs of a problem folder, by number (``sceneNNNN``/``requestNNNN``)."""
    folder = Path(folder)
    pairs = []
    for scene in sorted(folder.glob("scene*.yaml")):
        request = folder / scene.name.replace("scene", "request", 1)
        if not request.exists():
            raise MBMError(f"{scene}: no matching request file {request.name}")
        pairs.append((scene, request))
    if not pairs:
        raise MBMError(f"{folder}: no sceneNNNN.yaml files")
    return pairs


def default_mbm_urdf(problems: str | os.PathLike[str]) -> Path:
    """The robot URDF for a folder of problem families: ``panda_mbm/panda_spherized.urdf`` beside
    the folder, else in a folder above it (the shared data layout is ``data/mbm/problems`` with
    ``data/panda_mbm``); an error that lists every place looked in if none has it."""
    root = Path(problems).resolve()
    looked = []
    for folder in (root, *root.parents):
        candidate = folder / PANDA_MBM_URDF
        looked.append(str(candidate))
        if candidate.exists():
            return candidate
    raise FileNotFoundError(
        f"no robot URDF for {problems}: looked for {PANDA_MBM_URDF} in {len(looked)} places "
        f"({looked[0]}, ..., {looked[-1]}); pass --urdf"
    )

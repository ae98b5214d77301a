"""The viser scene of one scenario: every layer created once, then updated in place.

:class:`SceneLayers` holds the nodes of the live viewer and of the replay of a recorded run: the
robot (collision spheres as one batched mesh; the visual meshes of a URDF when one is given,
through viser's URDF support), control points, obstacles, point cloud, goal frame, end-effector
trace, every agent's predicted end-effector path in one line-segments node coloured by cost (and,
as a separate layer, their control points' paths), the best agent, the global planner's latest
control-point paths, and the best agent's field vectors as arrows at the end effector and control
points. Each ``show_*`` method moves nodes; none creates one, so long runs keep a fixed scene.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import trimesh
import viser
from scipy.spatial.transform import Rotation

from ..robot.kinematics import forward_kinematics
from ..world.camera import Camera
from ..world.cloud import PointCloud
from ..world.primitives import obstacle_states, scene_signed_distance
from ..world.scenarios import Scenario
from ..world.scene import World, scene_cloud
from ..world.shapes import SHAPES

CLOUD_COLOR = (30, 144, 255)
LAYERS = (
    "robot",
    "robot meshes",
    "control points",
    "obstacles",
    "cloud",
    "goal",
    "trace",
    "agents",
    "agent control points",
    "plan",
    "field vectors",
)
HIDDEN_BY_DEFAULT = ("agent control points",)
ARROW_LENGTH = 0.08  # m drawn per unit field vector


def cost_colors(cost: np.ndarray) -> np.ndarray:
    """Green (cheapest) to grey (most expensive) per agent, uint8 RGB."""
    finite = np.isfinite(cost)
    c = np.where(finite, cost, np.nan)
    lo, hi = (np.nanmin(c), np.nanmax(c)) if finite.any() else (0.0, 1.0)
    s = np.clip((np.nan_to_num(c, nan=hi) - lo) / max(hi - lo, 1e-9), 0, 1)[:, None]
    return ((1 - s) * np.array([40, 200, 80]) + s * np.array([170, 170, 170])).astype(np.uint8)


def polyline_segments(paths: np.ndarray) -> np.ndarray:
    """Paths (..., T, 3) as line segments (N, 2, 3) for one line-segments node."""
    paths = np.asarray(paths, np.float32)
    seg = np.stack([paths[..., :-1, :], paths[..., 1:, :]], axis=-2)
    return seg.reshape(-1, 2, 3)


def arrow_segments(origins: np.ndarray, vectors: np.ndarray, length: float) -> np.ndarray:
    """Arrows (shaft and a two-stroke head) from ``origins`` (m, 3) along ``vectors`` (m, 3)."""
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    v = np.asarray(vectors, np.float64).reshape(-1, 3)
    tip = o + length * v
    # a direction perpendicular to v for the head strokes
    side = np.cross(v, np.where(np.abs(v[:, 2:3]) < 0.9, [[0, 0, 1.0]], [[1.0, 0, 0]]))
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
    back = tip - 0.3 * length * v
    heads = [back + 0.15 * length * side, back - 0.15 * length * side]
    segs = [np.stack([o, tip], 1)] + [np.stack([tip, h], 1) for h in heads]
    return np.concatenate(segs).astype(np.float32)


def load_urdf_meshes(urdf: str | os.PathLike[str]) -> Any:
    """A ``yourdfpy.URDF`` with visual meshes; ``package://`` paths resolve next to the file."""
    import yourdfpy

    path = Path(urdf).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"URDF {path} not found")

    def handler(fname: str) -> str:
        return str(path.parent / fname.removeprefix("package://"))

    robot = yourdfpy.URDF.load(
        str(path),
        filename_handler=handler,
        build_collision_scene_graph=False,
        load_collision_meshes=False,
    )
    if not robot.scene.geometry:
        raise ValueError(f"URDF {path} has no visual meshes that could be loaded")
    return robot


class SceneLayers:
    """All nodes of one scenario's scene (see the module docstring)."""

    def __init__(
        self,
        server: viser.ViserServer,
        scenario: Scenario,
        world: World,
        urdf: Any | None = None,
        cameras: Sequence[Camera] = (),
    ):
        self.server, self.scenario, self.world = server, scenario, world
        scene = server.scene
        scene.reset()
        scene.set_up_direction("+z")
        cam = server.initial_camera
        cam.position, cam.look_at = framing_camera(scenario, world)
        cam.up = (0.0, 0.0, 1.0)
        scene.add_grid("/grid", width=2.0, height=2.0, cell_size=0.1)
        model = world.model
        ico = trimesh.creation.icosphere(subdivisions=2)
        n_sph = model.num_spheres
        self.robot = scene.add_batched_meshes_simple(
            "/robot/spheres",
            ico.vertices.astype(np.float32),
            ico.faces.astype(np.uint32),
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (n_sph, 1)),
            batched_positions=np.zeros((n_sph, 3)),
            batched_scales=np.asarray(model.sphere_radius, dtype=np.float32),
            batched_colors=(235, 235, 240),
        )
        self.meshes = None
        if urdf is not None:
            from viser.extras import ViserUrdf

            self.meshes = ViserUrdf(server, urdf, root_node_name="/robot/meshes")
            n_mesh = len(self.meshes.get_actuated_joint_names())
            if n_mesh < model.num_joints:
                raise ValueError(
                    f"the URDF has {n_mesh} actuated joints, the robot model "
                    f"{model.num_joints}: not the same arm"
                )
            self._mesh_q = np.zeros(n_mesh)
        self.cps = scene.add_point_cloud(
            "/robot/control_points",
            np.zeros((1 + model.num_cps, 3), np.float32),
            (250, 120, 20),
            point_size=0.03,
            point_shape="circle",
        )
        self.obstacles: list[Any] = []
        for i, ob in enumerate(scenario.obstacles):
            color = (200, 70, 60)
            method, kwargs = SHAPES[ob.shape].draw  # the shape table's viser call
            size = np.asarray(ob.size, dtype=np.float64)
            node: Any = getattr(scene, method)(
                f"/obstacles/{i}", color=color, opacity=0.5, **kwargs(size)
            )
            node.wxyz = np.asarray(ob.quat)
            self.obstacles.append(node)
        self.frusta = [_frustum(scene, cam) for cam in cameras]  # the depth cameras, if any
        n_pts = max(
            int(world.template.valid.shape[0]),
            sum(c.width * c.height for c in cameras),  # a camera frame's capacity
        )
        self._cloud_size = n_pts
        self.cloud = scene.add_point_cloud(
            "/cloud",
            np.zeros((n_pts, 3), np.float32),
            CLOUD_COLOR,
            point_size=0.006,  # small round points: the surfaces stay visible through them
            point_shape="circle",
            point_shading="flat",
        )
        goal = scene.add_frame(
            "/goal",
            wxyz=rot_to_wxyz(np.asarray(scenario.goal_rot)),
            position=np.asarray(scenario.goal_pos),
            axes_length=0.1,
            axes_radius=0.005,
        )

        def lines(name: str, color: tuple[int, int, int], width: float):
            # one node per layer, created empty and updated in place (pixels wide)
            empty = np.zeros((1, 2, 3))
            return scene.add_line_segments(
                name, empty, color, thickness=width, thickness_units="screen"
            )

        self.trace = lines("/trace", (250, 200, 0), 3)
        self.agents = lines("/agents/paths", (40, 200, 80), 2)  # every agent's prediction
        self.agent_cps = lines("/agents/control_points", (120, 180, 220), 1)
        self.best = lines("/agents/best", (230, 30, 30), 5)
        self.plan = lines("/plan", (150, 80, 220), 2)
        self.fields = lines("/fields", (255, 0, 200), 3)
        self.layer_nodes: dict[str, list[Any]] = {
            "robot": [self.robot],
            "robot meshes": [] if self.meshes is None else [self.meshes],
            "control points": [self.cps],
            "obstacles": self.obstacles,
            "cloud": [self.cloud, *self.frusta],
            "goal": [goal],
            "trace": [self.trace],
            "agents": [self.agents, self.best],
            "agent control points": [self.agent_cps],
            "plan": [self.plan],
            "field vectors": [self.fields],
        }
        self._fk = jax.jit(lambda q: forward_kinematics(model, q))
        self._cloud = jax.jit(lambda t: scene_cloud(world, t))
        self._obstacle_pos = jax.jit(lambda t: obstacle_states(world.obstacles, t)[0])

    def set_visible(self, layer: str, visible: bool) -> None:
        if layer not in self.layer_nodes:
            raise ValueError(f"unknown layer {layer!r}; expected one of {LAYERS}")
        for node in self.layer_nodes[layer]:
            if node is self.meshes and self.meshes is not None:
                self.meshes.show_visual = visible
            else:
                node.visible = visible

    def show_robot(self, q: np.ndarray) -> np.ndarray:
        """Spheres, meshes and control points at joint positions ``q``; returns the EE position."""
        kin = self._fk(jnp.asarray(q, self.world.model.dtype))
        ee = np.asarray(kin.ee_pos, np.float32)
        self.robot.batched_positions = np.asarray(kin.sphere_pos, np.float32)
        self.cps.points = np.concatenate([ee[None], np.asarray(kin.cp_pos, np.float32)])
        if self.meshes is not None:
            self._mesh_q[: len(q)] = np.asarray(q)
            self.meshes.update_cfg(self._mesh_q)
        self._kin = kin
        return ee

    def show_world(self, t: float, cloud: PointCloud | None = None) -> None:
        """Obstacles and point cloud at time ``t`` [s] (``cloud``: what a sensor sees instead
        of the scene's surface samples)."""
        tt = jnp.asarray(t)
        pos = np.asarray(self._obstacle_pos(tt))
        for i, node in enumerate(self.obstacles):
            node.position = pos[i]
        cloud = self._cloud(tt) if cloud is None else cloud
        pts = np.array(cloud.points, np.float32)
        if len(pts) < self._cloud_size:  # one node size: padding rows repeat a point
            pts = np.concatenate([pts, np.repeat(pts[:1], self._cloud_size - len(pts), 0)])
        valid = np.asarray(cloud.valid)
        if len(valid) < self._cloud_size:
            valid = np.concatenate([valid, np.zeros(self._cloud_size - len(valid), bool)])
        if valid.any():  # padding rows drawn on top of a real point (fixed node size)
            pts[~valid] = pts[valid][0]
        self.cloud.points = pts

    def show_trace(self, points: np.ndarray) -> None:
        if len(points) > 1:
            self.trace.points = polyline_segments(points)

    def show_agents(
        self,
        ee_paths: np.ndarray,
        cost: np.ndarray,
        best: int,
        cp_paths: np.ndarray | None = None,
    ) -> None:
        """Agents' predicted end-effector paths (A, T, 3) coloured by ``cost`` (A,), the best one
        in red; their control points' paths (A, T, k, 3) on the hidden-by-default layer."""
        ee_paths = np.asarray(ee_paths)
        colors = np.repeat(cost_colors(np.asarray(cost)), ee_paths.shape[1] - 1, axis=0)
        self.agents.points = polyline_segments(ee_paths)
        self.agents.colors = np.repeat(colors[:, None], 2, axis=1)
        self.best.points = polyline_segments(ee_paths[best])
        if cp_paths is not None:
            self.agent_cps.points = polyline_segments(np.moveaxis(np.asarray(cp_paths), -2, -3))

    def show_plan(self, cp_paths: np.ndarray) -> None:
        """The global plan's control-point paths (T, k1, 3)."""
        self.plan.points = polyline_segments(np.moveaxis(np.asarray(cp_paths), 1, 0))

    def show_fields(self, field: np.ndarray) -> None:
        """Field vectors (k1, obstacles, 3) as arrows at the end effector and control points
        of the robot's current pose (only obstacles with a non-zero vector)."""
        kin = self._kin
        points = np.concatenate([np.asarray(kin.ee_pos)[None], np.asarray(kin.cp_pos)])
        field = np.asarray(field, np.float64)
        if field.ndim != 3 or field.shape[0] != len(points) or field.shape[2] != 3:
            raise ValueError(
                f"field vectors must be ({len(points)} points, obstacles, 3), got {field.shape}"
            )
        origins = np.repeat(points[:, None], field.shape[1], axis=1).reshape(-1, 3)
        vectors = field.reshape(-1, 3)
        keep = np.linalg.norm(vectors, axis=1) > 1e-6
        if keep.any():
            self.fields.points = arrow_segments(origins[keep], vectors[keep], ARROW_LENGTH)


def _frustum(scene: Any, cam: Camera) -> Any:
    """A camera's frustum at its pose: viser draws it looking along +z of its frame with +y
    down the image (OpenCV's camera convention)."""
    return scene.add_camera_frustum(
        f"/cameras/{cam.name}",
        fov=float(np.radians(cam.fov_y)),
        aspect=cam.width / cam.height,
        scale=0.15,
        color=(30, 144, 255),
        wxyz=rot_to_wxyz(cam.axes()),
        position=np.asarray(cam.pos, float),
    )


def framing_camera(
    scenario: Scenario, world: World, fov_deg: float = 50.0
) -> tuple[np.ndarray, np.ndarray]:
    """A camera position and look-at point that frame the robot at its start, the start and the
    goal, from the direction (12 azimuths x 2 elevations) whose lines of sight to them cross
    the fewest obstacles (samples inside a primitive by its exact SDF; ties: the azimuth nearest
    the front-right view), at a distance that fits them in ``fov_deg``. So a scene never opens on
    the back of a wall with the robot behind it."""
    kin = forward_kinematics(world.model, jnp.asarray(scenario.q_start, world.model.dtype))
    body = np.asarray(kin.sphere_pos, np.float64)[::4]
    targets = np.concatenate([body, np.asarray(scenario.goal_pos)[None], np.zeros((1, 3))])
    look = 0.5 * (targets.min(axis=0) + targets.max(axis=0))
    radius = float(np.max(np.linalg.norm(targets - look, axis=1))) + 0.15
    dist = radius / np.sin(np.radians(fov_deg) / 2)
    obs = world.obstacles
    pos0 = obstacle_states(obs, jnp.zeros((), world.model.dtype))[0]
    best: tuple[float, float, np.ndarray] | None = None
    for elev in (30.0, 50.0):
        for az in np.arange(0.0, 360.0, 30.0):
            a, e = np.radians(az), np.radians(elev)
            d = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
            eye = look + dist * d
            s = np.linspace(0.05, 0.95, 24)[None, :, None]
            samples = eye[None, None] + s * (targets[:, None] - eye[None, None])
            sdf = np.asarray(
                scene_signed_distance(
                    obs, pos0, jnp.asarray(samples.reshape(-1, 3), obs.pos0.dtype)
                )
            )
            blocked = float(np.sum(sdf.min(axis=1) < 0.0)) if sdf.size else 0.0
            turn = abs(((az - 320.0) + 180.0) % 360.0 - 180.0) + (elev - 30.0)
            if best is None or (blocked, turn) < (best[0], best[1]):
                best = (blocked, turn, eye)
    assert best is not None
    return best[2], look


def rot_to_wxyz(r: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return np.array([w, x, y, z])

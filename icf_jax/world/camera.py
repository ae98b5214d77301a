"""Simulated depth cameras: what a robot sees of its scene, by MuJoCo ray casting.

A :class:`Camera` (pose by position and look-at target, resolution, vertical field of view,
range noise, frame rate, range) casts one ray per pixel with ``mj_multiRay`` against a MuJoCo
model of the obstacles alone (the robot is not in it: a real setup masks the robot out of its
depth image by its own kinematics), so nearer surfaces hide farther ones — occlusion as a real
camera has it — and no OpenGL is needed. A :class:`DepthSensor` merges its cameras' hits into a
:class:`~icf_jax.world.cloud.PointCloud` the controllers use instead of the scene's surface
samples:

- points: ray origin + measured range x direction, the range with Gaussian noise (std
  ``Camera.noise``), hits beyond ``max_range`` dropped;
- normals: the k-nearest-neighbour PCA estimate of ``cloud_from_points``, oriented toward the
  camera that saw each point (MuJoCo's exact surface normals are used only by the tests, to check
  the estimate);
- obstacle ids: Euclidean clusters (``cluster_radius``, by default three pixel pitches at
  1.5 m), associated frame to frame with the
  previous frame's clusters by nearest centroid, so an obstacle keeps its id (and the field
  vectors the agents chose for it) while it is in view; clusters beyond the field's obstacle
  capacity share its last id;
- velocities: from the known motion of the obstacle each ray hit (the simulation knows it; a real
  system would track the clusters), zero for a static scene (whose cloud is then ``still``).

- a distance map of the frame's points (:mod:`~icf_jax.world.distance_map`, ``map_cell``) for
  what needs distances rather than forces: the agents' clearance cost and the global planner's
  validity check, so that a run with a sensor uses nothing of the scene but what the cameras see
  (the MuJoCo judge alone checks the true geometry).

Frames come at the camera rate (``DepthSensor.rate``, the fastest camera's); between frames the
last one is held, as a controller would.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import jax.numpy as jnp
import mujoco
import numpy as np

from .cloud import PointCloud, cloud_from_points, empty_cloud
from .distance_map import MAP_CELL, SHADOW, View, build_distance_map, robot_map_box
from .downsample import default_voxel, voxel_downsample
from .mujoco_scene import obstacle_spec
from .obstacles import Obstacle, ObstacleError
from .scene import World, with_fixed_cloud

# Neighbour budget per control point for camera clouds: one shape for every frame (no
# recompilation); a frame that overflows it is counted (Command.overflow), not truncated silently
CANDIDATES = 512


@dataclasses.dataclass(frozen=True)
class Camera:
    """One depth camera; lengths in m, angles in degrees, rate in Hz."""

    name: str
    pos: tuple[float, float, float]
    target: tuple[float, float, float]  # the point it looks at (image up: world +z)
    # 160 x 120 px: points ~1 cm apart at 1.2 m, so the map misses an edge by less than a
    # finger's radius (64 x 48 left the fingers 2-3 cm of unseen wall edge)
    width: int = 160
    height: int = 120
    fov_y: float = 58.0  # vertical field of view (a RealSense D435's depth: 58 x 87 deg)
    noise: float = 0.002  # std of the range noise
    rate: float = 15.0
    max_range: float = 3.0

    def __post_init__(self) -> None:
        for key in ("pos", "target"):
            v = np.asarray(getattr(self, key), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ObstacleError(f"camera {self.name!r}: {key} must be 3 finite numbers [m]")
        if np.linalg.norm(np.subtract(self.target, self.pos)) < 1e-6:
            raise ObstacleError(f"camera {self.name!r}: target equals pos")
        for key in ("width", "height"):
            v = getattr(self, key)
            if not isinstance(v, int) or not 1 <= v <= 4096:
                raise ObstacleError(f"camera {self.name!r}: {key} = {v!r}; expected 1..4096 pixels")
        checks = (
            ("fov_y", 0 < self.fov_y < 180, "in (0, 180) degrees"),
            ("noise", 0 <= self.noise < 1, "in [0, 1) m"),
            ("rate", 0 < self.rate <= 1000, "in (0, 1000] Hz"),
            ("max_range", 0 < self.max_range <= 100, "in (0, 100] m"),
        )
        for key, ok, want in checks:
            if not (ok and math.isfinite(getattr(self, key))):
                raise ObstacleError(f"camera {self.name!r}: {key} = {getattr(self, key)}; {want}")

    def axes(self) -> np.ndarray:
        """The camera frame in the world (3 x 3, columns: image right, image down, forward; the
        OpenCV camera convention)."""
        forward = np.subtract(self.target, self.pos).astype(np.float64)
        forward /= np.linalg.norm(forward)
        up = np.array([0.0, 0.0, 1.0])
        if abs(forward @ up) > 0.999:  # looking straight down or up: image up along +x
            up = np.array([1.0, 0.0, 0.0])
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        return np.stack([right, np.cross(forward, right), forward], axis=1)

    def rays(self) -> np.ndarray:
        """Unit ray directions (height x width, 3) in the world frame, row-major from the top
        left pixel."""
        right, down, forward = self.axes().T
        half_h = math.tan(math.radians(self.fov_y) / 2)
        half_w = half_h * self.width / self.height
        u = (np.arange(self.width) + 0.5) / self.width * 2 - 1
        v = (np.arange(self.height) + 0.5) / self.height * 2 - 1
        d = (
            forward[None, None]
            + u[None, :, None] * half_w * right[None, None]
            + v[:, None, None] * half_h * down[None, None]
        )
        return (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)


# Presets around the robot base at the origin, looking at the middle of its workspace
_AIM = (0.45, 0.0, 0.35)
CAMERA_PRESETS: dict[str, Camera] = {
    "front": Camera("front", (1.7, 0.0, 0.9), _AIM),
    "left": Camera("left", (0.6, 1.4, 1.0), _AIM),
    "right": Camera("right", (0.6, -1.4, 1.0), _AIM),
    "top": Camera("top", (0.45, 0.0, 2.2), _AIM),
    "back": Camera("back", (-0.9, 0.3, 1.4), _AIM),
}
DEFAULT_CAMERAS = ("front", "left")


def cameras_from_names(names: Sequence[str]) -> tuple[Camera, ...]:
    """Preset cameras by name; a one-line error naming the choices for an unknown one."""
    unknown = [n for n in names if n not in CAMERA_PRESETS]
    if unknown or not names:
        raise ObstacleError(
            f"unknown cameras {unknown or list(names)}; expected some of {sorted(CAMERA_PRESETS)}"
        )
    return tuple(CAMERA_PRESETS[n] for n in names)


@dataclasses.dataclass
class Frame:
    """One frame of all cameras (host side): hits in the world frame and what made them."""

    t: float
    points: np.ndarray  # (n, 3) measured points [m]
    camera: np.ndarray  # (n,) index of the camera that saw each point
    obstacle: np.ndarray  # (n,) index of the obstacle each ray hit (ground truth, for tests)
    true_normals: np.ndarray  # (n, 3) MuJoCo's surface normals at the noise-free hits (tests)
    velocities: np.ndarray  # (n, 3) [m/s], the hit obstacle's at t
    # per camera (height, width): the measured range [m] of each pixel, the camera's range
    # where its ray hit nothing
    depth: tuple[np.ndarray, ...] = ()


class DepthSensor:
    """The cameras of a scene, their frames, and the segmented cloud of each frame."""

    def __init__(
        self,
        obstacles: Sequence[Obstacle],
        cameras: Sequence[Camera],
        *,
        capacity: int | None = None,
        max_obstacles: int | None = None,
        cluster_radius: float | None = None,
        associate: float = 0.15,
        map_cell: float = MAP_CELL,
        shadow: float = SHADOW,
        voxel: float | None = None,
        seed: int = 0,
    ):
        if not cameras:
            raise ObstacleError("a depth sensor needs at least one camera")
        self.obstacles = tuple(obstacles)
        self.cameras = tuple(cameras)
        self.rate = max(c.rate for c in self.cameras)
        self.capacity = capacity or sum(c.width * c.height for c in self.cameras)
        self.max_obstacles = max(1, max_obstacles or len(self.obstacles))
        # points of one surface are about range x pixel pitch apart (more where it is slanted):
        # by default 3 pitches at 1.5 m, at least 5 cm, so that a surface stays one cluster
        pitch = max(math.radians(c.fov_y) / c.height for c in self.cameras)
        self.cluster_radius = cluster_radius or max(0.05, 3 * pitch * 1.5)
        self.associate = associate
        self.map_cell = map_cell
        self.shadow = shadow  # m behind a still hit that the map counts as occupied (0: none)
        # m: the forces' cloud is downsampled to this voxel (None: the robot's median sphere
        # radius, 0: not downsampled)
        if voxel is not None and not (math.isfinite(voxel) and voxel >= 0):
            raise ObstacleError(f"voxel = {voxel}; expected a length >= 0 [m] (0: no downsampling)")
        self.voxel = voxel
        self._box: tuple | None = None  # the robot's distance-map grid, on the first frame
        self.rng = np.random.default_rng(seed)
        spec, self._mocap_names = obstacle_spec(self.obstacles)
        self.mj = spec.compile()
        self.data = mujoco.MjData(self.mj)
        self._mocap = np.array([self.mj.body(n).mocapid[0] for n in self._mocap_names], int)
        body_of_geom = self.mj.geom_bodyid
        bodies = [self.mj.body(n).id for n in self._mocap_names]
        self._geom_obstacle = np.array([bodies.index(b) for b in body_of_geom], int)
        self._rays = [c.rays() for c in self.cameras]
        self._centroids: dict[int, np.ndarray] = {}  # label -> centroid of the last frame
        self.moving = any(ob.motion.kind != "static" for ob in self.obstacles)

    def frame(self, t: float) -> Frame:
        """Every camera's hits at time ``t`` [s] (obstacles posed at t)."""
        for i, ob in enumerate(self.obstacles):
            self.data.mocap_pos[self._mocap[i]] = ob.position_at(t)
        mujoco.mj_kinematics(self.mj, self.data)
        pts, cams, obs, nrm, depth = [], [], [], [], []
        for c, (cam, rays) in enumerate(zip(self.cameras, self._rays, strict=True)):
            n = len(rays)
            geom = np.zeros(n, np.int32)
            dist = np.zeros(n)
            normal = np.zeros((n, 3))
            origin = np.asarray(cam.pos, dtype=np.float64)
            mujoco.mj_multiRay(
                self.mj, self.data, origin, rays.reshape(-1), None, True, -1, geom, dist,
                normal.reshape(-1), n, cam.max_range,
            )  # fmt: skip
            hit = (geom >= 0) & (dist >= 0) & (dist <= cam.max_range)
            measured = dist[hit] + self.rng.normal(0.0, cam.noise, int(hit.sum()))
            pts.append(origin[None] + measured[:, None] * rays[hit])
            cams.append(np.full(int(hit.sum()), c))
            obs.append(self._geom_obstacle[geom[hit]])
            nrm.append(normal[hit])
            image = np.full(n, cam.max_range)
            image[hit] = measured
            depth.append(image.reshape(cam.height, cam.width))
        obstacle = np.concatenate(obs)
        vel = np.zeros((len(obstacle), 3))
        if self.moving:
            h = 1e-4
            v = np.array([(ob.position_at(t + h) - ob.position_at(t - h)) / (2 * h)
                          for ob in self.obstacles])  # fmt: skip
            vel = v[obstacle] if len(obstacle) else vel
        return Frame(t, np.concatenate(pts), np.concatenate(cams), obstacle,
                     np.concatenate(nrm), vel, tuple(depth))  # fmt: skip

    def cloud(self, t: float, dtype=jnp.float32) -> PointCloud:
        """The segmented cloud of the frame at ``t``: estimated normals, associated cluster ids,
        the hit obstacles' velocities (none for a static scene)."""
        return self._segmented(self.frame(t), dtype)

    def _segmented(self, f: Frame, dtype) -> PointCloud:
        if len(f.points) < 3:  # (almost) nothing in view: an empty cloud of the same capacity
            return empty_cloud(self.capacity, moving=self.moving, dtype=dtype)
        sensors = np.asarray([c.pos for c in self.cameras], dtype=np.float64)[f.camera]
        cloud = cloud_from_points(
            f.points,
            self.capacity,
            cluster_radius=self.cluster_radius,
            sensor=sensors,
            velocities=f.velocities if self.moving else None,
            dtype=dtype,
        )
        labels = self._associate(f.points, np.asarray(cloud.obstacle_id)[: len(f.points)])
        ids = np.zeros(self.capacity, np.int32)
        ids[: len(labels)] = np.minimum(labels, self.max_obstacles - 1)
        return cloud.replace(obstacle_id=jnp.asarray(ids))

    def sensed(self, world: World, t: float) -> World:
        """``world`` sensing this sensor's frame at ``t``: a fixed cloud and its culling index
        (for the forces) and the frame's distance map (for the agents' clearance and the global
        planner), of the same shapes every frame."""
        f = self.frame(t)
        dtype = world.model.dtype
        full = self._segmented(f, dtype)
        if self._box is None:
            self._box = robot_map_box(world.model, self.map_cell)
        origin, dims = self._box
        labels = np.asarray(full.obstacle_id)[: len(f.points)]
        distance = build_distance_map(
            f.points,
            origin,
            self.map_cell,
            dims,
            velocities=f.velocities if self.moving else None,
            labels=labels,
            num_movers=self.max_obstacles,
            t0=t,
            views=self._views_of(f),
            seen_by=f.camera,
            shadow=self.shadow,
            dtype=dtype,
        )
        # the forces need no more than a point per sphere-sized voxel (the map keeps them all)
        voxel = self.voxel if self.voxel is not None else default_voxel(world.model)
        cloud = voxel_downsample(full, voxel) if voxel > 0 else full
        sensed = with_fixed_cloud(world, cloud, max_candidates=CANDIDATES)
        return sensed.replace(distance=distance)

    def _views_of(self, f: Frame) -> tuple[View, ...]:
        """``f``'s depth images with their cameras' poses and fields of view (map shadows)."""
        views = []
        for cam, image in zip(self.cameras, f.depth, strict=True):
            tan_h = math.tan(math.radians(cam.fov_y) / 2)
            views.append(View(np.asarray(cam.pos, np.float64), cam.axes(),
                              (tan_h * cam.width / cam.height, tan_h), image))  # fmt: skip
        return tuple(views)

    def _associate(self, points: np.ndarray, clusters: np.ndarray) -> np.ndarray:
        """Cluster labels renamed after the previous frame's: each cluster takes the label of
        the nearest previous centroid within ``associate`` (nearest pairs first), the others the
        smallest free labels."""
        k = int(clusters.max()) + 1
        cents = np.stack([points[clusters == c].mean(axis=0) for c in range(k)])
        prev = sorted(self._centroids)
        names = np.full(k, -1)
        if prev:
            old = np.stack([self._centroids[p] for p in prev])
            d = np.linalg.norm(cents[:, None] - old[None], axis=-1)
            used: set[int] = set()
            for flat in np.argsort(d, axis=None):
                i, j = np.unravel_index(flat, d.shape)
                if d[i, j] > self.associate:
                    break
                if names[i] < 0 and prev[j] not in used:
                    names[i] = prev[j]
                    used.add(prev[j])
        free = (x for x in range(k + len(prev)) if x not in set(names.tolist()))
        for i in range(k):
            if names[i] < 0:
                names[i] = next(free)
        self._centroids = {int(names[i]): cents[i] for i in range(k)}
        return names[clusters]

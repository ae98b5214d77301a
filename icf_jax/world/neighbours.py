"""Range culling of a point cloud: a uniform grid over the robot's workspace, so that each control
point touches only the cloud points near it (static shapes throughout).

A :class:`GridSpec` (static) fixes the grid: an axis-aligned box of ``dims`` cells of side
``cell`` [m] from ``origin``, a query ``radius`` [m] and a per-query budget ``max_candidates``.
:func:`build_index` sorts the cloud's valid points by cell (one sort, jittable; run it when the
cloud changes: once for a static scene, once per sensor frame) and keeps each cell's start and
count in the sorted order. :func:`gather` then lists, for each query point x, the points of every
cell that intersects the ball |p - x| <= radius, packed into ``max_candidates`` slots: a prefix
sum over the visited cells' counts and a scatter-add of per-cell offsets with a second prefix sum
map slots to sorted positions. Every point within ``radius`` of x is in the list unless the list
overflows; the overflow (candidates that did not fit) is returned per query, so callers count
and report it instead of truncating silently.

Points outside the box are dropped from the index. A box that contains every reachable control
point grown by ``radius`` (:func:`workspace_grid`) loses nothing: such points are farther than
``radius`` from every control point.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._pytree import PyTree, static
from ..robot.model import RobotModel
from .cloud import PointCloud


class GridSpec(PyTree):
    """A uniform grid (all static): ``dims`` cells of side ``cell`` [m] from ``origin`` [m]."""

    origin: tuple[float, float, float] = static()
    cell: float = static()
    dims: tuple[int, int, int] = static()
    radius: float = static()  # query radius [m]: d_range (and the APF's rho_0) must not exceed it
    max_candidates: int = static()  # slots per query point

    @property
    def num_cells(self) -> int:
        return self.dims[0] * self.dims[1] * self.dims[2]

    @property
    def span(self) -> int:
        """Cells visited per axis by one query."""
        return 2 * math.ceil(self.radius / self.cell) + 1


def workspace_grid(
    center: Float[np.ndarray, " 3"],
    reach: float,
    radius: float = 0.25,
    cell: float | None = None,
    max_candidates: int = 2048,
) -> GridSpec:
    """A grid covering the ball of ``reach`` [m] around ``center`` (e.g. the robot base) grown by
    ``radius``; cells of ``radius / 4`` unless given (fewer candidates than larger cells, at
    span**3 = 729 cell lookups per query)."""
    for name, v in (("reach", reach), ("radius", radius)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v} must be a positive length [m]")
    if max_candidates < 1:
        raise ValueError(f"max_candidates = {max_candidates} must be >= 1")
    cell = radius / 4 if cell is None else float(cell)
    if not (math.isfinite(cell) and cell > 0):
        raise ValueError(f"cell = {cell} must be a positive length [m]")
    half = reach + radius
    n = math.ceil(2 * half / cell)
    c = np.asarray(center, dtype=np.float64).reshape(3)
    origin = tuple(float(v) for v in c - n * cell / 2)
    return GridSpec(
        origin=origin,  # type: ignore[arg-type]
        cell=cell,
        dims=(n, n, n),
        radius=float(radius),
        max_candidates=int(max_candidates),
    )


def reach_bound(model: RobotModel) -> float:
    """An upper bound [m] on the distance from the world origin of every control point, the end
    effector and every collision sphere's surface over all configurations (the chain's offsets
    added up; a hinge moves a point by at most twice its anchor's offset)."""
    body_pos = np.linalg.norm(np.asarray(model.body_pos, dtype=np.float64), axis=-1)
    joint_pos = np.linalg.norm(np.asarray(model.joint_pos, dtype=np.float64), axis=-1)
    bound = np.zeros(model.num_bodies)
    for b, parent in enumerate(model.body_parent):
        own = body_pos[b] + 2 * sum(
            joint_pos[j] for j, jb in enumerate(model.joint_body) if jb == b
        )
        bound[b] = own + (bound[parent] if parent >= 0 else 0.0)
    spheres = np.linalg.norm(np.asarray(model.sphere_center, dtype=np.float64), axis=-1)
    spheres = spheres + np.asarray(model.sphere_radius, dtype=np.float64)
    cps = np.linalg.norm(np.asarray(model.cp_pos, dtype=np.float64), axis=-1)
    ee = float(np.linalg.norm(np.asarray(model.ee_pos, dtype=np.float64)))
    reach = [bound[model.ee_body] + ee]
    reach += [bound[b] + r for b, r in zip(model.sphere_body, spheres, strict=True)]
    reach += [bound[b] + r for b, r in zip(model.cp_body, cps, strict=True)]
    return float(max(reach))


def robot_grid(
    model: RobotModel, radius: float = 0.25, cell: float | None = None, max_candidates: int = 2048
) -> GridSpec:
    """:func:`workspace_grid` around the world origin for everything ``model`` can reach: the
    same grid (one compilation) for every scene of this robot."""
    return workspace_grid(np.zeros(3), reach_bound(model), radius, cell, max_candidates)


class CloudIndex(PyTree):
    """A cloud's points sorted by grid cell: ``order`` (point indices, valid points in the box
    first), per cell the start in ``order`` and the count, and the points' data in that order as
    rows (``features``: x, y, z, normal x, y, z, obstacle id, valid; then the velocity unless the
    cloud is ``still``), so a query gathers whole rows of one array."""

    order: Int[Array, " n"]
    start: Int[Array, " num_cells"]
    count: Int[Array, " num_cells"]
    features: Float[Array, "n f"]
    spec: GridSpec = static()
    still: bool = static(default=False)


def _cell_coords(spec: GridSpec, x: Float[Array, "... 3"]) -> Int[Array, "... 3"]:
    origin = jnp.asarray(spec.origin, x.dtype)
    return jnp.floor((x - origin) / spec.cell).astype(jnp.int32)


def _flat(spec: GridSpec, c: Int[Array, "... 3"]) -> Int[Array, " ..."]:
    return (c[..., 0] * spec.dims[1] + c[..., 1]) * spec.dims[2] + c[..., 2]


@jax.jit
def build_index(cloud: PointCloud, spec: GridSpec) -> CloudIndex:
    """Sort ``cloud``'s valid points by cell (jittable; invalid and out-of-box points last)."""
    if cloud.points.ndim != 2:
        raise ValueError(f"build_index needs a flat cloud (n, 3), got {cloud.points.shape}")
    c = _cell_coords(spec, cloud.points)
    inside = jnp.all((c >= 0) & (c < jnp.asarray(spec.dims)), axis=-1) & cloud.valid
    key = jnp.where(inside, _flat(spec, jnp.clip(c, 0, jnp.asarray(spec.dims) - 1)), spec.num_cells)
    order = jnp.argsort(key, stable=True).astype(jnp.int32)
    # per-cell counts by a scatter-add, starts by their exclusive prefix sum: O(n + cells)
    count = jnp.zeros(spec.num_cells + 1, jnp.int32).at[key].add(1)[: spec.num_cells]
    start = jnp.cumsum(count) - count
    dtype = cloud.points.dtype
    columns = [
        cloud.points,
        cloud.normals,
        cloud.obstacle_id[:, None].astype(dtype),  # exact below 2**24 obstacles
        cloud.valid[:, None].astype(dtype),
    ]
    if not cloud.still:
        columns.append(cloud.velocities)
    features = jnp.concatenate(columns, axis=1)[order]
    return CloudIndex(
        order=order,
        start=start.astype(jnp.int32),
        count=count,
        features=features,
        spec=spec,
        still=cloud.still,
    )


def visit_stencil(spec: GridSpec) -> np.ndarray:
    """The cells a query may visit, as offsets from its own cell: every cell whose nearest point
    is within ``radius`` of some point of the query's cell (per axis, max(0, |offset| - 1)
    cells apart). A query visits a subset of these (:func:`gather` cuts each column's z extent
    to its ball), and some query position in the cell visits each of them."""
    half = spec.span // 2
    r = np.arange(-half, half + 1)
    gap = np.maximum(np.abs(r) - 1, 0) * spec.cell
    g2 = gap[:, None, None] ** 2 + gap[None, :, None] ** 2 + gap[None, None, :] ** 2
    return g2 <= spec.radius**2 * (1 + 1e-9)


def candidate_bound(index: CloudIndex) -> int:
    """An upper bound on the candidates of any query of ``index``: the most points in the
    :func:`visit_stencil` around any cell (host-side: the cell counts convolved with the
    stencil, through FFTs). Tighter than the span**3 cube around the cell (about 0.7 of it for
    cells of radius / 4), which costs every query slots it never fills."""
    spec = index.spec
    counts = np.asarray(index.count, dtype=np.float64).reshape(spec.dims)
    stencil = visit_stencil(spec).astype(np.float64)
    shape = [d + spec.span - 1 for d in spec.dims]
    axes = (0, 1, 2)
    spectrum = np.fft.rfftn(counts, shape, axes) * np.fft.rfftn(stencil, shape, axes)
    conv = np.fft.irfftn(spectrum, shape, axes)
    return int(np.rint(conv.max()))


def fitted(index: CloudIndex, multiple: int = 128) -> CloudIndex:
    """``index`` with the candidate budget set to :func:`candidate_bound`, rounded up to
    ``multiple`` slots (fewer distinct shapes, fewer compilations): no query can overflow it."""
    bound = max(candidate_bound(index), 1)
    budget = -(-bound // multiple) * multiple
    return index.replace(spec=index.spec.replace(max_candidates=budget))


class Neighbours(PyTree):
    """Candidate points of K query points: their positions in the index's sorted order, which
    slots hold a point, and how many candidates did not fit the budget (0 unless the list
    overflowed). ``index`` gives the cloud indices."""

    position: Int[Array, "k m"]
    valid: Bool[Array, "k m"]
    overflow: Int[Array, " k"]
    order: Int[Array, " n"]

    @property
    def index(self) -> Int[Array, "k m"]:
        return self.order[self.position]


def _column_offsets(span: int) -> np.ndarray:
    r = np.arange(span) - span // 2
    return np.stack(np.meshgrid(r, r, indexing="ij"), -1).reshape(-1, 2).astype(np.int32)


_BLOCK = 64


def _prefix_sum(a: Int[Array, "k m"]) -> Int[Array, "k m"]:
    """Inclusive prefix sum over the last axis as two blocked products with triangular ones
    (exact for integer sums below 2**24 in float32). XLA's CPU cumsum over a few thousand
    slots costs ~4x as much (measured: 0.18 against 0.047 ms for 5 x 4096)."""
    k, m = a.shape
    if m % _BLOCK:
        return jnp.cumsum(a, axis=-1)
    nb = m // _BLOCK
    f = a.reshape(k, nb, _BLOCK).astype(jnp.float32)
    upper = jnp.triu(jnp.ones((_BLOCK, _BLOCK), jnp.float32))
    hi = jax.lax.Precision.HIGHEST
    inner = jnp.einsum("kbi,ij->kbj", f, upper, precision=hi)
    totals = inner[..., -1]
    before = jnp.einsum(
        "kb,bc->kc", totals, jnp.triu(jnp.ones((nb, nb), jnp.float32)), precision=hi
    )
    return (inner + (before - totals)[..., None]).reshape(k, m).astype(a.dtype)


@jax.jit
def gather(index: CloudIndex, x: Float[Array, "k 3"]) -> Neighbours:
    """The points of every cell within ``spec.radius`` of each of the K points ``x`` (jittable).

    Cells are numbered with z fastest, so the cells of one (x, y) column that meet the ball are
    one contiguous range of the sorted points: a query visits span**2 column ranges (the z
    extent of each cut to the ball) instead of span**3 cells.
    """
    spec = index.spec
    dims = jnp.asarray(spec.dims, jnp.int32)
    r = spec.radius
    origin = jnp.asarray(spec.origin, x.dtype)
    cols = _cell_coords(spec, x)[:, None, :2] + jnp.asarray(_column_offsets(spec.span))[None]
    inside = jnp.all((cols >= 0) & (cols < dims[:2]), axis=-1)  # (k, c)
    lo = origin[:2] + cols.astype(x.dtype) * spec.cell
    xy = x[:, None, :2]
    gap = jnp.maximum(jnp.maximum(lo - xy, xy - (lo + spec.cell)), 0.0)
    gap_sq = gap[..., 0] ** 2 + gap[..., 1] ** 2
    half = jnp.sqrt(jnp.maximum(r * r - gap_sq, 0.0))  # z half-extent of the ball over the column
    z = x[:, None, 2]
    z_lo = jnp.floor((z - half - origin[2]) / spec.cell).astype(jnp.int32)
    z_hi = jnp.floor((z + half - origin[2]) / spec.cell).astype(jnp.int32)
    use = inside & (gap_sq <= r * r) & (z_hi >= 0) & (z_lo < dims[2])
    z_lo, z_hi = jnp.clip(z_lo, 0, dims[2] - 1), jnp.clip(z_hi, 0, dims[2] - 1)
    cols = jnp.clip(cols, 0, dims[:2] - 1)
    base = (cols[..., 0] * dims[1] + cols[..., 1]) * dims[2]
    first, last = base + z_lo, base + z_hi
    start = index.start[first]
    count = jnp.where(use, index.start[last] + index.count[last] - start, 0)  # (k, c)
    cum = jnp.cumsum(count, axis=-1)  # inclusive
    num = cum[:, -1]
    m = spec.max_candidates
    # Slot s of column j (first slot first[j] = cum[j] - count[j]) holds sorted position
    # s + o[j], o[j] = start[j] - first[j]. Scatter-add the steps o[j] - o[j-1] at first[j]
    # and a prefix sum over the slots gives every slot its column's offset (columns of zero
    # count share their first slot with the next one; their steps telescope away).
    first_slot = cum - count
    offset = start - first_slot
    step = offset - jnp.pad(offset[:, :-1], ((0, 0), (1, 0)))
    rows = jnp.broadcast_to(jnp.arange(x.shape[0])[:, None], first_slot.shape)
    deltas = jnp.zeros((x.shape[0], m + 1), offset.dtype)
    deltas = deltas.at[rows, jnp.minimum(first_slot, m)].add(step)[:, :m]
    slots = jnp.arange(m, dtype=cum.dtype)
    pos = slots[None] + _prefix_sum(deltas)
    valid = slots[None] < num[:, None]
    pos = jnp.clip(jnp.where(valid, pos, 0), 0, index.order.shape[0] - 1)
    return Neighbours(
        position=pos, valid=valid, overflow=jnp.maximum(num - m, 0), order=index.order
    )


@jax.jit
def gather_cloud(index: CloudIndex, nb: Neighbours) -> PointCloud:
    """The candidate points as a per-query cloud: arrays (k, m, ...) instead of (n, ...).

    One gather of whole rows of the index's features (contiguous, the fastest gather on CPU:
    measured 0.04 ms for 5 x 2048 rows of 8 floats against 0.10 ms for the same as columns)."""
    f = index.features[nb.position]  # (k, m, f)
    velocities = f[..., 8:11] if not index.still else jnp.zeros_like(f[..., 0:3])
    return PointCloud(
        points=f[..., 0:3],
        normals=f[..., 3:6],
        velocities=velocities,
        obstacle_id=f[..., 6].astype(jnp.int32),
        valid=nb.valid & (f[..., 7] > 0.5),
        still=index.still,
    )


def per_obstacle_rows(
    table: Float[Array, "k j c"], obstacle_id: Int[Array, "k m"] | Int[Array, " m"]
) -> Float[Array, "k m c"]:
    """``table[q, obstacle_id[q, s]]`` for every query q and slot s (e.g. each candidate's field
    vector; ``obstacle_id`` (m,): the same slots for every query), ids within the table. Up to
    :data:`SELECT_OBSTACLES` obstacles as a chain of selects, which XLA fuses into the loop
    that reads the rows: XLA:CPU's gather read every entry apart (the control command at 1,000
    points 39.4 -> 32.7 us for 2 obstacles, 68.7 -> 57.6 us for 8; one process, 2 CPU cores,
    the same command). Beyond, one gather of whole rows of the flattened table
    (``take_along_axis`` built a (k, m, 3) index array per call instead: the largest buffer of
    an agent step on a 10,000-point cloud)."""
    k, j = table.shape[0], table.shape[1]
    ids = obstacle_id if obstacle_id.ndim == 2 else obstacle_id[None]
    if j <= SELECT_OBSTACLES:
        rows = jnp.broadcast_to(table[:, None, 0], (k, ids.shape[1], *table.shape[2:]))
        for o in range(1, j):
            rows = jnp.where((ids == o)[..., None], table[:, None, o], rows)
        return rows
    flat = jnp.arange(k, dtype=ids.dtype)[:, None] * j + ids
    return table.reshape(k * j, *table.shape[2:])[flat]


SELECT_OBSTACLES = 24  # the most obstacles :func:`per_obstacle_rows` looks up by selects

"""Candidate lists kept across commands while the control points move little (Verlet lists).

A real robot's control points move a few millimetres per 10 ms command, while the range-culled
gather of :mod:`world.neighbours` rebuilds every control point's candidate list from the grid at
every command. A :class:`SkinList` instead holds, per query point, the cloud points that can
matter to it anywhere within ``skin`` [m] of the position it was built at (its anchor), compacted
to the few slots they need; a command reuses it as long as every query point is within ``skin``
of its anchor, and the caller rebuilds it when one is not (:func:`moved` says how far they are).

Which points can matter (exact for the control law's masks, so the forces are those of every
point up to float rounding — a test):

- every row: valid points within ``reach + skin`` of the anchor (a point within ``reach`` of a
  position within ``skin`` of the anchor is within ``reach + skin`` of the anchor);
- ``facing`` rows keep only points whose normal faces the anchor within the skin,
  ``n . (p - anchor) < skin``: the circular-field, repulsive and fallback sums use only points
  with ``n . (p - x) < 0`` (unit normals), which roughly halves the list;
- ``nearest`` rows (the end effector, whose closest point enters the priority weight) also keep
  every point within ``d0 + 2 skin`` of the anchor, d0 being the row's closest valid point at the
  anchor: the closest point seen from within ``skin`` of the anchor is among them.

A list that would need more than its ``slots`` says so in ``count`` (per row: the points that
belong in it); the caller grows the slots and rebuilds, so nothing is silently dropped.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .._pytree import PyTree
from .cloud import PointCloud
from .neighbours import CloudIndex, gather, gather_cloud, per_obstacle_rows


class SkinList(PyTree):
    """Per-query candidate clouds (arrays (k, m, ...)) valid while each query point stays within
    ``skin`` [m] of ``anchor`` [m]; ``count`` (k,) the points that belong in each list (more than
    m: it overflowed) and ``index_overflow`` the grid gather's own overflow (0 for a
    :func:`~world.neighbours.fitted` index)."""

    cloud: PointCloud
    current: Float[Array, "k m 3"] | None  # n x b per kept point, for fixed field vectors
    anchor: Float[Array, "k 3"]
    skin: Float[Array, ""]
    count: Int[Array, " k"]
    index_overflow: Int[Array, ""]


@partial(jax.jit, static_argnames=("slots",))
def build_skin(
    index: CloudIndex,
    x: Float[Array, "k 3"],
    reach: float | Array,
    skin: float | Array,
    slots: int,
    facing: Bool[Array, " k"],
    nearest: Bool[Array, " k"],
    field: Float[Array, "k obstacles 3"] | None = None,
) -> SkinList:
    """The lists of the K query points ``x`` [m] (jittable; ``slots`` static): every point within
    ``reach + skin`` of each, cut as the module docstring says. The index's radius must be at least
    ``reach + skin`` (checked by the caller, who knows both). With ``field`` (fixed field vectors
    per query point and obstacle) each kept point's current n x b is computed here, once."""
    nb = gather(index, x)
    local = gather_cloud(index, nb)
    d = local.points - x[:, None]
    dist = jnp.sqrt(jnp.sum(d * d, axis=-1))
    near_all = local.valid & (dist <= reach + skin)
    d0 = jnp.min(jnp.where(near_all, dist, jnp.inf), axis=-1, keepdims=True)
    faces = jnp.sum(local.normals * d, axis=-1) < skin
    closest = dist <= d0 + 2.0 * skin
    keep = near_all & (~facing[:, None] | faces | (nearest[:, None] & closest))
    # the kept points packed into the first slots, in their gathered order: each one's slot is
    # its rank among the kept (a prefix sum); the others, and any beyond the slots, go nowhere
    rank = jnp.cumsum(keep, axis=-1) - 1
    count = (rank[:, -1] + 1).astype(jnp.int32)
    slot = jnp.where(keep & (rank < slots), rank, slots)  # slots = out of bounds: dropped
    rows = jnp.broadcast_to(jnp.arange(x.shape[0])[:, None], slot.shape)

    def pack(a: Array) -> Array:
        out = jnp.zeros((x.shape[0], slots, *a.shape[2:]), a.dtype)
        return out.at[rows, slot].set(a, mode="drop")

    kept = local.replace(
        points=pack(local.points),
        normals=pack(local.normals),
        velocities=pack(local.velocities),
        obstacle_id=pack(local.obstacle_id),
        valid=pack(keep),
    )
    current = None
    if field is not None:
        b = per_obstacle_rows(field, kept.obstacle_id)
        current = jnp.cross(kept.normals, b.astype(kept.normals.dtype))
    return SkinList(
        cloud=kept,
        current=current,
        anchor=x,
        skin=jnp.asarray(skin, x.dtype),
        count=count,
        index_overflow=jnp.sum(nb.overflow).astype(jnp.int32),
    )


def moved(skin: SkinList, x: Float[Array, "k 3"]) -> Float[Array, ""]:
    """How far [m] the farthest query point is from its anchor (the list holds while <= skin)."""
    return jnp.sqrt(jnp.max(jnp.sum((x - skin.anchor) ** 2, axis=-1)))

"""The pre-planner's compiled validity checker: ``sphere_check.c`` through ``ctypes``.

The C source takes each primitive's distance from the shape table (``world.shapes``: one entry
per primitive), is compiled once per source text with the system's C compiler (``$CC``, else
``cc``/``gcc``/``clang``) into ``~/.cache/icf_jax/native`` (``$XDG_CACHE_HOME`` respected) and
loaded with ``ctypes``; processes that start together compile to private files and rename them
into place, so they never load a half-written library. Without a compiler, or with
``ICF_JAX_NATIVE=off`` (to compare), :func:`library` returns None (without a compiler, with one
warning) and :class:`~icf_jax.global_planning.validity.SphereValidity` keeps its MuJoCo/NumPy
path.

:class:`SphereChecker` holds one robot's kinematic chain (read from a compiled MuJoCo model:
hinge and slide joints, body and joint offsets, the sphere geoms) and one set of static primitives,
as flat float64 arrays the C side reads in place. No JAX, no OMPL here (the worker imports it).
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import mujoco
import numpy as np

from ..world.shapes import SHAPE_NAMES, SHAPES

SOURCE = Path(__file__).with_name("sphere_check.c")
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


def source() -> str:
    """The C source with the shape table's distances filled in (case k: ``SHAPE_NAMES[k]``)."""
    cases = "\n".join(
        f"    case {k}: {{ {SHAPES[name].c_distance} }}" for k, name in enumerate(SHAPE_NAMES)
    )
    return SOURCE.read_text().replace("/* SHAPE_DISTANCES */", cases)


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "icf_jax" / "native"


def _compiler() -> str | None:
    cc = os.environ.get("CC")
    if cc:
        return cc
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return name
    return None


def _compile(text: str) -> Path | None:
    """The shared library of ``text``, compiled unless the cache holds it (None: no compiler or
    a failed compile, with a warning naming why)."""
    key = hashlib.sha256((text + platform.machine()).encode()).hexdigest()[:16]
    target = _cache_dir() / f"sphere_check-{key}.so"
    if target.exists():
        return target
    cc = _compiler()
    if cc is None:
        warnings.warn(
            "no C compiler found (set CC): the pre-planner checks validity through MuJoCo "
            "(~20x slower)",
            stacklevel=3,
        )
        return None
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp) / "sphere_check.c"
        src.write_text(text)
        out = Path(tmp) / target.name
        cmd = [cc, "-O3", "-fPIC", "-shared", "-o", str(out), str(src), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["(no message)"])[0]
            warnings.warn(
                f"compiling the pre-planner's checker failed ({cc}: {first}): validity goes "
                "through MuJoCo (~20x slower)",
                stacklevel=3,
            )
            return None
        os.replace(out, target)  # atomic: a concurrent process loads either file, both whole
    return target


_LIB: list[ctypes.CDLL | None] = []


def library() -> ctypes.CDLL | None:
    """The loaded checker library (compiled on first use), or None without a C compiler."""
    if not _LIB:
        off = os.environ.get("ICF_JAX_NATIVE", "").lower() == "off"
        path = None if off else _compile(source())
        lib = None if path is None else ctypes.CDLL(str(path))
        if lib is not None:
            p = ctypes.c_void_p
            for name, args, res in (
                ("sc_valid", [p, p], ctypes.c_int),
                ("sc_valid_batch", [p, p, ctypes.c_int, p], ctypes.c_int),
                ("sc_clearance", [p, p], ctypes.c_double),
                ("sc_clearance_batch", [p, p, ctypes.c_int, p], None),
                ("sc_sphere_centres", [p, p, p], None),
                ("sc_segments", [p, p, p], ctypes.c_int),
                ("sc_motion", [p, p, p], ctypes.c_int),
            ):
                fn = getattr(lib, name)
                fn.argtypes, fn.restype = args, res
        _LIB.append(lib)
    return _LIB[0]


class _Model(ctypes.Structure):
    """``sc_model`` of sphere_check.c, field for field."""

    _fields_ = [
        ("nbody", ctypes.c_int),
        *[(n, ctypes.c_void_p) for n in ("parent", "pos", "rot", "jtype", "jq", "jpos")],
        *[(n, ctypes.c_void_p) for n in ("jaxis", "jq0", "bcen", "brad", "sfirst", "spos")],
        ("srad", ctypes.c_void_p),
        ("nobs", ctypes.c_int),
        *[(n, ctypes.c_void_p) for n in ("otype", "opos", "orot", "osize", "ohalf")],
        ("margin", ctypes.c_double),
        ("nq", ctypes.c_int),
        ("segment", ctypes.c_double),
        ("checks", ctypes.c_longlong),
        *[(n, ctypes.c_void_p) for n in ("frame", "work", "queue")],
        ("max_segments", ctypes.c_int),
        ("scen", ctypes.c_void_p),
    ]


class SphereChecker:
    """Validity of states and motions of one robot among static primitives, in C.

    ``mj``: a compiled MuJoCo model holding the robot; ``spheres``: its sphere geom ids (the
    collision spheres); ``nq``: the joint values a state holds (``qpos[:nq]``; the rest stay at
    ``qpos0``); primitives as ``shape`` (names), ``size`` (n, 3), ``pos`` (n, 3) [m], ``rot``
    (n, 3, 3) world-from-local; ``margin`` [m]. Raises ValueError for a joint the C kinematics
    does not model (ball or free joints, two joints on one body).
    """

    def __init__(
        self,
        lib: ctypes.CDLL,
        mj: mujoco.MjModel,
        spheres: np.ndarray,
        nq: int,
        shape: np.ndarray,
        size: np.ndarray,
        pos: np.ndarray,
        rot: np.ndarray,
        margin: float,
    ) -> None:
        self._lib = lib
        geom_body = mj.geom_bodyid[spheres]
        chain: set[int] = set()
        for body in set(int(x) for x in geom_body):
            b = body
            chain.add(b)  # the world body (0) too where spheres sit on it
            while b != 0:
                b = int(mj.body_parentid[b])
                chain.add(b)
        if 0 not in geom_body:
            chain.discard(0)
        bodies = sorted(chain)  # MuJoCo numbers parents before children
        index = {b: i for i, b in enumerate(bodies)}
        n = len(bodies)
        parents = [index.get(int(mj.body_parentid[b]), -1) if b else -1 for b in bodies]
        a: dict[str, np.ndarray] = {
            "parent": np.array(parents, np.int32),
            "pos": np.array([mj.body_pos[b] for b in bodies], float).reshape(n, 3),
            "jtype": np.zeros(n, np.int32),
            "jq": np.full(n, -1, np.int32),
            "jpos": np.zeros((n, 3)),
            "jaxis": np.zeros((n, 3)),
            "jq0": np.zeros(n),
        }
        rot_b = np.zeros((n, 9))
        for i, b in enumerate(bodies):
            mujoco.mju_quat2Mat(rot_b[i], mj.body_quat[b])
            count, adr = int(mj.body_jntnum[b]), int(mj.body_jntadr[b])
            if count > 1:
                raise ValueError(f"body {mj.body(b).name!r} has {count} joints; expected at most 1")
            if count == 1:
                kind = int(mj.jnt_type[adr])
                if kind not in (_HINGE, _SLIDE):
                    raise ValueError(
                        f"joint {mj.joint(adr).name!r} is of type {kind}; expected hinge or slide"
                    )
                qadr = int(mj.jnt_qposadr[adr])
                a["jtype"][i] = 1 if kind == _HINGE else 2
                a["jq"][i] = qadr if qadr < nq else -1
                a["jpos"][i], a["jaxis"][i] = mj.jnt_pos[adr], mj.jnt_axis[adr]
                a["jq0"][i] = mj.qpos0[qadr]
        a["rot"] = rot_b
        order = np.argsort([index[int(b)] for b in geom_body], kind="stable")
        self.spheres = np.asarray(spheres)[order]  # the order of sphere_centres' rows
        owner = np.array([index[int(b)] for b in mj.geom_bodyid[self.spheres]], dtype=int)
        a["spos"] = np.array(mj.geom_pos[self.spheres], float).reshape(-1, 3)
        a["srad"] = np.array(mj.geom_size[self.spheres, 0], float)
        a["sfirst"] = np.searchsorted(owner, np.arange(n + 1)).astype(np.int32)
        a["bcen"], a["brad"] = np.zeros((n, 3)), np.zeros(n)
        for i in range(n):
            s = slice(a["sfirst"][i], a["sfirst"][i + 1])
            if s.start < s.stop:
                c = a["spos"][s].mean(axis=0)
                a["bcen"][i] = c
                a["brad"][i] = np.max(np.linalg.norm(a["spos"][s] - c, axis=1) + a["srad"][s])
        kinds = {name: k for k, name in enumerate(SHAPE_NAMES)}
        a["otype"] = np.array([kinds[str(s)] for s in shape], np.int32)
        a["opos"] = np.array(pos, float).reshape(-1, 3)
        a["orot"] = np.array(rot, float).reshape(-1, 9)
        a["osize"] = np.array(size, float).reshape(-1, 3)
        local = np.array(
            [SHAPES[str(k)].half_extent(z) for k, z in zip(shape, a["osize"], strict=True)], float
        ).reshape(-1, 3)
        a["ohalf"] = np.einsum("nij,nj->ni", np.abs(a["orot"].reshape(-1, 3, 3)), local)
        a["frame"] = np.zeros((n, 12))
        a["scen"] = np.zeros((len(self.spheres), 3))
        self._arrays = {k: np.ascontiguousarray(v) for k, v in a.items()}
        self._model = _Model(nbody=n, nobs=len(a["otype"]), margin=float(margin), nq=int(nq))
        for k, v in self._arrays.items():
            setattr(self._model, k, v.ctypes.data)
        self.nq = int(nq)
        self._ptr = ctypes.addressof(self._model)
        self._q = (ctypes.c_double * (2 * self.nq))()  # two states: motions' ends
        self._qa = ctypes.addressof(self._q)
        self._qb = self._qa + 8 * self.nq
        self.set_segment(1.0, 1)

    def set_segment(self, segment: float, max_segments: int) -> None:
        """A motion's states are ``segment`` [rad] apart at most (OMPL's longest valid segment);
        ``max_segments``: the most a motion can need (the space's extent / segment)."""
        work = np.zeros(2 * self.nq)
        queue = np.zeros(2 * (max_segments + 2), np.int32)
        self._arrays.update(work=work, queue=queue)
        self._model.work, self._model.queue = work.ctypes.data, queue.ctypes.data
        self._model.segment, self._model.max_segments = float(segment), int(max_segments) + 2

    @property
    def checks(self) -> int:
        """States checked so far, inside motions included."""
        return int(self._model.checks)

    def _q_ptr(self, q: np.ndarray) -> tuple[np.ndarray, int]:
        arr = np.ascontiguousarray(q, dtype=np.float64)
        if arr.shape[-1] != self.nq:
            raise ValueError(f"joint vector must have {self.nq} values, got shape {arr.shape}")
        return arr, arr.ctypes.data

    def valid(self, q: np.ndarray) -> bool:
        """True if every sphere keeps more than the margin from every primitive at ``q``."""
        arr, p = self._q_ptr(q)
        return bool(self._lib.sc_valid(self._ptr, p))

    def valid_batch(self, qs: np.ndarray) -> np.ndarray:
        """:meth:`valid` of configurations (k, nq) in one call: (k,) bool."""
        arr, p = self._q_ptr(np.atleast_2d(qs))
        out = np.empty(len(arr), np.int32)
        self._lib.sc_valid_batch(self._ptr, p, len(arr), out.ctypes.data)
        return out.astype(bool)

    def valid_values(self, values: list[float]) -> bool:
        """:meth:`valid` of ``nq`` plain floats (an OMPL state's ``state[0:n]``; no NumPy)."""
        self._q[: self.nq] = values  # type: ignore[assignment]  # ctypes takes floats
        return bool(self._lib.sc_valid(self._ptr, self._qa))

    def motion_values(self, a: list[float], b: list[float]) -> bool:
        """True if the straight motion ``a`` -> ``b`` is valid (``a`` assumed valid): OMPL's
        discrete motion check (end state, then bisection) at :meth:`set_segment`'s spacing."""
        n = self.nq
        self._q[:n] = a  # type: ignore[assignment]  # ctypes takes floats
        self._q[n:] = b  # type: ignore[assignment]
        ok = self._lib.sc_motion(self._ptr, self._qa, self._qb)
        if ok < 0:
            raise RuntimeError("motion longer than the checker's segment bound")
        return bool(ok)

    def segments(self, a: np.ndarray, b: np.ndarray) -> int:
        """Segments of the motion ``a`` -> ``b`` (OMPL's ``validSegmentCount``)."""
        arr_a, pa = self._q_ptr(a)
        arr_b, pb = self._q_ptr(b)
        return int(self._lib.sc_segments(self._ptr, pa, pb))

    def clearance(self, q: np.ndarray) -> float:
        """Minimum over spheres and primitives of (signed distance - radius) [m] at ``q``."""
        arr, p = self._q_ptr(q)
        return float(self._lib.sc_clearance(self._ptr, p))

    def clearance_batch(self, qs: np.ndarray) -> np.ndarray:
        """:meth:`clearance` of configurations (k, nq): (k,)."""
        arr, p = self._q_ptr(np.atleast_2d(qs))
        out = np.empty(len(arr))
        self._lib.sc_clearance_batch(self._ptr, p, len(arr), out.ctypes.data)
        return out

    def sphere_centres(self, q: np.ndarray) -> np.ndarray:
        """World centres (spheres, 3) [m] of ``self.spheres`` at ``q``."""
        arr, p = self._q_ptr(q)
        out = np.empty((len(self.spheres), 3))
        self._lib.sc_sphere_centres(self._ptr, p, out.ctypes.data)
        return out


def max_segments(extent: float, segment: float) -> int:
    """The most segments a motion inside a space of maximum extent ``extent`` can need."""
    return int(math.ceil(extent / segment)) + 1

"""GPU kernel census without a GPU: ``predict_batch`` compiled ahead of time for an H100.

XLA's GPU compiler runs here in full (fusion, scheduling, the Pallas pair kernel through
Triton); only running the program needs a device. The script lists the kernels one iteration of
the rollout loop launches, each with the line of icf_jax it comes from, so that a change to the
step's code can be checked for what it does to the GPU program on the 2-core VM, between the
few device runs a session gets. It does not time anything: the profile on a device
(``scripts/profile_agents.py``) does. A count is not a time: 19 fewer of 165 kernels per loop
iteration left 4,096 agents x 1,000 points as fast as before on an H200 (docs/benchmarks.md,
2026-12-24, tenth session). It also sums what the kernels outside the loop write (before the
rollout and after it, e.g. the record's exact distances: 5.5 GB at 4,096 agents until their
distances fused into their minimum, 1.1 GB since; thirteenth session). It also counts the
instructions of one thread of the pair kernel (``fields.pair_kernel``), by opcode: the PTX of
XLA's dump of the program, and the machine code (SASS) ``ptxas`` makes of it, with its
registers per thread (which bound how many of the kernel's one-warp programs an SM holds at
once). That kernel is about 45 % of a step on an H200, where it issues about 70 % of the
instructions the GPU could (docs/benchmarks.md, eleventh session), so fewer instructions per
pair is what speeds it up.

Needs JAX's CUDA plugin of this jaxlib's version (the ``gpu-aot`` extra, pinned: ``pip install
-c constraints.txt -e '.[gpu-aot]' "jax-cuda13-plugin==$(python -c 'import jaxlib;
print(jaxlib.__version__)')"``), in an environment of its own: with it installed, JAX looks for
a GPU at every start. Writes a section
of docs/benchmarks.md (``--no-write``: print only).

    python scripts/gpu_kernels.py [--agents 4096] [--points 1000] [--steps 200] [--unroll 4]
"""

from __future__ import annotations

import os

# before JAX starts: no device to look for, and no driver whose version the plugin could check
os.environ["CUDA_VISIBLE_DEVICES"] = "-1"
os.environ["JAX_SKIP_CUDA_CONSTRAINTS_CHECK"] = "1"
# and XLA's dump of the program (its PTX, for the pair kernel's instruction census), removed
# at exit however the script ends
import atexit  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

DUMP = tempfile.mkdtemp(prefix="icf_gpu_kernels_")
atexit.register(shutil.rmtree, DUMP, ignore_errors=True)
os.environ["XLA_FLAGS"] = " ".join(
    [os.environ.get("XLA_FLAGS", ""), f"--xla_dump_to={DUMP}", "--xla_dump_hlo_module_re=predict"]
)

import argparse  # noqa: E402
import collections  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax.experimental import topologies  # noqa: E402
from jax.sharding import NamedSharding, PartitionSpec  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"

# The target: an H100 SXM (NVIDIA's data sheet and the CUDA occupancy limits of compute
# capability 9.0: 132 SMs, 50 MB L2, 80 GB HBM3 at 3.35 TB/s, 228 KB shared memory per SM).
H100 = """
gpu_device_info {
  threads_per_block_limit: 1024 threads_per_warp: 32 shared_memory_per_block: 49152
  shared_memory_per_core: 233472 threads_per_core_limit: 2048 core_count: 132
  fpus_per_core: 128 block_dim_limit_x: 2147483647 block_dim_limit_y: 65535
  block_dim_limit_z: 65535 memory_bandwidth: 3352320000000 l2_cache_size: 52428800
  clock_rate_ghz: 1.98 device_memory_size: 84929347584 shared_memory_per_block_optin: 232448
  cuda_compute_capability { major: 9 minor: 0 }
  registers_per_core_limit: 65536 registers_per_block_limit: 65536
}
platform_name: "CUDA"
dnn_version_info { major: 9 minor: 7 }
runtime_version { major: 13 minor: 0 }
device_description_str: "NVIDIA H100 80GB HBM3"
"""

NO_KERNEL = ("parameter", "get-tuple-element", "tuple", "bitcast", "constant", "after-all",
             "opt-barrier")  # fmt: skip


def act_as_gpu() -> None:
    """Make icf_jax's trace-time platform choices (``jax.default_backend()``: blocks, unroll;
    the pair kernel's presence) those of a GPU: there is none in this process."""
    from icf_jax.fields import pair_kernel

    jax.default_backend = lambda: "gpu"
    pair_kernel._available = lambda: True  # type: ignore[assignment]


def sources(hlo: str) -> dict[int, str]:
    """Stack frame id -> the innermost icf_jax location ("file.py:function:line") in it,
    past the sum helpers of ``icf_jax._sums`` where the frames name their caller."""

    def table(name: str) -> list[str]:
        start = hlo.index(f"\n{name}\n") + len(name) + 2
        return hlo[start : hlo.index("\n\n", start)].splitlines()

    files = {int(n): f.strip('"') for n, f in (row.split(" ", 1) for row in table("FileNames"))}
    funcs = {int(n): f.strip('"') for n, f in (row.split(" ", 1) for row in table("FunctionNames"))}
    where = {}
    for row in table("FileLocations"):
        i, f, fn, line = map(int, re.findall(r"\d+", row)[:4])
        where[i] = (files[f], f"{Path(files[f]).name}:{funcs[fn]}:{line}")
    frames = {}
    for row in table("StackFrames"):
        i, loc, parent = map(int, re.findall(r"\d+", row)[:3])
        frames[i] = (loc, parent)
    out = {}
    for i in frames:
        j, seen, found = i, set(), []
        while j in frames and j not in seen:
            seen.add(j)
            loc, j = frames[j]
            path, label = where[loc]
            if "icf_jax" in path and "/jax/" not in path:
                found.append(label)
                if not path.endswith("_sums.py"):
                    break
        if found:
            out[i] = found[-1]
    return out


def _computations(hlo: str) -> dict[str, str]:
    """The compiled program's computations by name (``ENTRY`` for the entry computation)."""
    out = {}
    for block in re.split(r"\n(?=%|ENTRY )", hlo):
        head = block.split("\n", 1)[0]
        if head.startswith("%"):
            out[head.split()[0][1:]] = block
        elif head.startswith("ENTRY "):
            out["ENTRY"] = block
    return out


def _kernels(hlo: str, computation: str) -> list[tuple[str, str, str, str]]:
    """(instruction, result shape, opcode, source) of every kernel a computation launches."""
    computations = _computations(hlo)
    where = sources(hlo)
    rows = []
    for line in computations[computation].splitlines()[1:]:
        m = re.match(r"\s+(?:ROOT )?%([\w.\-]+) = (\(.*?\)|\S+) ([a-z\-]+)\(", line)
        if m is None or m.group(3) in NO_KERNEL:
            continue
        called = re.search(r"calls=%([\w.\-]+)", line)
        # the fusion's last instruction with a source (a multi-output fusion's root is a tuple)
        inner = (
            computations[called.group(1)] if called and called.group(1) in computations else line
        )
        frames = re.findall(r"stack_frame_id=(\d+)", inner)
        name, shape, op = m.group(1), m.group(2), m.group(3)
        rows.append((name, shape, op, where.get(int(frames[-1]), "") if frames else ""))
    return rows


def body_kernels(hlo: str, trip_count: int) -> list[tuple[str, str, str]]:
    """(kernel, output shape, source) of every kernel in the body of the loop that runs
    ``trip_count`` times."""
    loop = re.search(r'body=%([\w.\-]+)[^\n]*"known_trip_count":\{"n":"' + str(trip_count), hlo)
    if loop is None:
        raise SystemExit(f"no loop of {trip_count} iterations in the compiled program")
    return [
        (name if op in ("fusion", "custom-call") else op, shape[:48], label)
        for name, shape, op, label in _kernels(hlo, loop.group(1))
    ]


BYTES = {"f64": 8, "f32": 4, "s32": 4, "u32": 4, "f16": 2, "bf16": 2, "s8": 1, "u8": 1, "pred": 1}


def _megabytes(shape: str) -> float:
    """Bytes [MB] of an HLO result shape (an array, or a tuple of arrays)."""
    total = 0
    for dtype, dims in re.findall(r"([a-z]+[0-9]*)\[([0-9,]*)\]", shape):
        n = 1
        for d in filter(None, dims.split(",")):
            n *= int(d)
        total += n * BYTES.get(dtype, 4)
    return total / 1e6


def entry_kernels(hlo: str) -> list[tuple[str, float, str]]:
    """(kernel, MB it writes, source) of every kernel outside the loops (the program's entry
    computation: before the rollout and after it, e.g. the record's exact distances)."""
    return [
        (name, _megabytes(shape), label)
        for name, shape, op, label in _kernels(hlo, "ENTRY")
        if op in ("fusion", "custom-call")
    ]


PAIR_KERNEL = "rigid_block_sums"  # the Pallas kernel's name (fields.pair_kernel)


def kernel_ptx(dump: str, kernel: str) -> Path:
    """The file of XLA's PTX dump that defines ``kernel``."""
    for path in sorted(Path(dump).glob("*.ptx")):
        if f".entry {kernel}(" in path.read_text():
            return path
    raise SystemExit(f"no PTX of the kernel {kernel!r} in XLA's dump ({dump})")


def ptx_census(dump: str, kernel: str) -> collections.Counter[str]:
    """Instructions of ``kernel`` in XLA's PTX dump, per thread, by opcode (the name before
    its first dot; ``@%p`` predicates dropped): the kernel's loop over its pairs is unrolled,
    so this is the work of one thread of one program, before the PTX assembler."""
    text = kernel_ptx(dump, kernel).read_text()
    start = text.find(f".entry {kernel}(")
    body = text[text.find("{", start) : text.find("\n}", start)]
    ops: collections.Counter[str] = collections.Counter()
    for line in body.splitlines():
        words = line.split()
        if words and words[0].startswith("@"):
            words = words[1:]
        if words and words[0][0].isalpha() and not words[0].startswith("$"):
            ops[words[0].split(".")[0].rstrip(";")] += 1
    return ops


def _cuda_tool(name: str) -> str | None:
    """A CUDA binary (ptxas, cuobjdump) from NVIDIA's wheels in this environment, or PATH."""
    import importlib.util

    spec = importlib.util.find_spec("nvidia")
    for root in [] if spec is None else list(spec.submodule_search_locations or []):
        for path in sorted(Path(root).glob(f"*/bin/{name}")):
            return str(path)
    return shutil.which(name)


def sass_census(dump: str, kernel: str) -> tuple[collections.Counter[str], int] | None:
    """Machine instructions (SASS, sm_90a) of ``kernel``, by opcode, and its registers per
    thread: XLA's PTX assembled with ``ptxas`` and listed with ``cuobjdump``, as the device's
    driver would (None without the two tools: the ``gpu-aot`` extra brings them). What runs is
    this, not the PTX: ``ptxas`` folds address arithmetic and drops the inline loads' moves."""
    import subprocess

    ptxas, cuobjdump = _cuda_tool("ptxas"), _cuda_tool("cuobjdump")
    if ptxas is None or cuobjdump is None:
        return None
    source = kernel_ptx(dump, kernel)
    cubin = Path(dump) / "pair_kernel.cubin"
    log = subprocess.run(
        [ptxas, "-arch=sm_90a", "-O3", "-v", str(source), "-o", str(cubin)],
        capture_output=True, text=True, check=True,
    ).stderr  # fmt: skip
    listing = subprocess.run(
        [cuobjdump, "-sass", "-fun", kernel, str(cubin)], capture_output=True, text=True, check=True
    ).stdout
    ops: collections.Counter[str] = collections.Counter()
    for line in listing.splitlines():
        found = re.match(r"\s+/\*[0-9a-f]{4}\*/\s+(?:@!?U?P[0-9T]+\s+)?([A-Z][A-Z0-9_]*)", line)
        if found:
            ops[found.group(1)] += 1
    block = log[log.find(f"entry function '{kernel}'") :]
    registers = re.search(r"Used (\d+) registers", block)
    return ops, int(registers.group(1)) if registers else -1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=int, default=4096)
    parser.add_argument("--points", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--unroll", type=int, default=None)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    try:
        topology = topologies.get_topology_desc(
            platform="cuda", target_config=H100, topology="1x1x1"
        )
    except (RuntimeError, NotImplementedError, ValueError) as err:
        raise SystemExit(
            f"no CUDA compiler here ({err}); install JAX's CUDA plugin (docstring)"
        ) from None
    act_as_gpu()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_agents import agents, world_with_points

    from icf_jax.agents.batch import default_unroll, predict_batch, snapshot_world
    from icf_jax.bench.report import today, update_section

    unroll = default_unroll() if args.unroll is None else args.unroll
    if args.steps % unroll:
        raise SystemExit(f"--steps {args.steps} is not a multiple of --unroll {unroll}")
    mesh = topologies.make_mesh(topology, (1,), ("x",))
    sharding = NamedSharding(mesh, PartitionSpec())

    def spec(tree):
        return jax.tree.map(
            lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sharding), tree
        )

    world = snapshot_world(world_with_points(args.points), jnp.float32(0.0))
    params, states = agents(world, args.agents)
    lowered = jax.jit(predict_batch, static_argnums=(3, 4)).lower(
        spec(params), spec(states), spec(world), args.steps, unroll
    )
    hlo = lowered.compile().as_text() or ""
    rows = body_kernels(hlo, args.steps // unroll)
    per_source = collections.Counter(label or "(no icf_jax line)" for _, _, label in rows)
    head = (
        f"`python scripts/gpu_kernels.py --agents {args.agents} --points {args.points} "
        f"--steps {args.steps}`: `predict_batch` compiled for an H100 without a GPU (JAX "
        f"{jax.__version__}); one loop iteration ({unroll} agent steps) launches {len(rows)} "
        f"kernels, {len(rows) / unroll:.1f} per agent step. Date: {today()}."
    )
    print(head)
    for name, shape, label in rows:
        print(f"  {name:<40} {shape:<48} {label}")
    outside = entry_kernels(hlo)
    largest = max(outside, key=lambda r: r[1])
    beyond = (
        f"Outside the loop: {len(outside)} kernels writing {sum(r[1] for r in outside):,.0f} MB"
        f" in all, the largest {largest[1]:,.0f} MB (`{largest[2]}`)."
    )
    print(beyond)
    head += " " + beyond
    ops = ptx_census(DUMP, PAIR_KERNEL)
    census = (
        f"The pair kernel `{PAIR_KERNEL}` in XLA's PTX: {sum(ops.values())} instructions per "
        "thread (one thread of one (agent, block) program, before the PTX assembler): "
        + ", ".join(f"{op} {n}" for op, n in ops.most_common())
        + "."
    )
    sass = sass_census(DUMP, PAIR_KERNEL)
    if sass is not None:
        sass_ops, registers = sass
        census += (
            f" Assembled for sm_90a (`ptxas -O3`, listed by `cuobjdump -sass`): "
            f"{sum(sass_ops.values())} machine instructions, {registers} registers per thread: "
            + ", ".join(f"{op} {n}" for op, n in sass_ops.most_common(12))
            + "."
        )
    print(census)
    if args.no_write:
        return
    lines = ["| kernels per loop iteration | icf_jax line |", "|---:|---|"]
    lines += [f"| {n} | `{label}` |" for label, n in per_source.most_common()]
    body = "\n".join(["### GPU kernels of an agent step, counted without a GPU", "", head, "",
                      census, "", *lines])  # fmt: skip
    update_section(DOCS, "gpu-kernels", body, "Benchmarks")
    print(f"wrote {DOCS}")


if __name__ == "__main__":
    main()

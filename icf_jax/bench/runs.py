"""One benchmark run as a JSON-ready record, its failure cause, and a resumable log of records.

Every suite (paper table, randomized, MotionBenchMaker) is a list of jobs ``(method, problem,
seed)``; a job's record is :meth:`RunResult.summary` plus the seed, the wall time, the failure
cause and a coarse end-effector path (for the figures). Records are appended to a JSON-lines
file as they finish, so an interrupted suite resumes where it stopped; jobs can run in parallel
worker processes (``jobs > 1``), each with its own JAX runtime.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from .._files import atomic_write_text
from ..world.scenarios import Scenario
from .backends import LOCAL, Backend, Job, executor
from .report import device_description

CAUSES = (
    "success", "collision", "timeout", "stalled", "joint limit", "no global plan", "numerical",
)  # fmt: skip
PATH_POINTS = 200  # end-effector path points kept per record


def failure_cause(record: dict[str, Any]) -> str:
    """One of :data:`CAUSES` for a run record.

    ``no global plan``: a global planner alone found none, or an ICF run ended without success
    and without a single solved plan; ``joint limit``: a stall or timeout at a joint limit.
    """
    if record["success"]:
        return "success"
    reason = record["reason"]
    planner = record.get("planner") or {}
    if reason.startswith("no global plan"):
        return "no global plan"
    if "plan_requests" in planner and not (planner.get("plan_results") or {}).get("solved"):
        return "no global plan"
    if reason in ("stalled", "timeout") and record.get("at_joint_limit"):
        return "joint limit"
    return reason if reason in CAUSES else "numerical"


def split_label(label: str) -> tuple[str, str]:
    """A suite's method label ``METHOD`` or ``METHOD@PROFILE`` as (method, profile): the same
    method in another system profile (``planners.profile``) is another row of a table."""
    method, _, prof = label.partition("@")
    return method, prof or "default"


def known_label(label: str) -> bool:
    """Whether ``label`` names a global planner alone, or a method in a known profile."""
    from ..planners.profile import PROFILES
    from ..planners.registry import GLOBAL_METHODS, METHODS

    method, prof = split_label(label)
    return label in GLOBAL_METHODS or (method in METHODS and prof in PROFILES)


def profile_label(method: str, profile: str) -> str:
    """The label of ``method`` run in ``profile`` (global planners alone have no profile)."""
    from ..planners.registry import GLOBAL_METHODS

    return method if profile == "default" or method in GLOBAL_METHODS else f"{method}@{profile}"


def run_method(
    method: str, scenario: Scenario, seed: int = 0, budget: float = 0.5, refine: int = 0
) -> dict[str, Any]:
    """Simulate ``method`` on ``scenario`` in lockstep mode (global methods open loop, planning
    ``budget`` [s]; agent planners with ``refine`` optax steps a cycle, recorded as method
    ``M+refineN``) and return its record. ``method`` may carry a profile (``icf-prm@paper``,
    :func:`split_label`), kept in the record's method."""
    from ..planners.profile import PROFILES
    from ..planners.registry import GLOBAL_METHODS, METHODS, make_planner
    from ..sim.open_loop import simulate_global
    from ..sim.simulate import simulate
    from ..world.scene import build_world

    label = method
    method, prof = split_label(label)
    if prof not in PROFILES:
        raise ValueError(
            f"unknown profile {prof!r} in {label!r}; expected one of {sorted(PROFILES)}"
        )
    t0 = time.perf_counter()
    if method in GLOBAL_METHODS and prof == "default":
        result = simulate_global(scenario, method, time_budget=budget, seed=seed)
    elif method in METHODS:
        world = build_world(scenario)
        planner = make_planner(method, world, scenario, seed=seed, refine=refine, profile_name=prof)
        result = simulate(scenario, planner=planner, world=world)
    else:
        known = sorted(METHODS) + sorted(GLOBAL_METHODS)
        raise ValueError(f"unknown method {label!r}; expected one of {known}")
    if result.reason == "interrupted":  # Ctrl-C / SIGTERM mid-run: not a result to record
        raise KeyboardInterrupt
    record = result.summary()
    record["method"] = label
    if refine:
        record["method"] = f"{label}+refine{refine}"
    ee = np.asarray(result.ee_pos)
    keep = np.unique(np.linspace(0, len(ee) - 1, min(PATH_POINTS, len(ee))).astype(int))
    record.update(
        seed=seed,
        wall_s=time.perf_counter() - t0,
        host=device_description(),  # logs resumed on another machine stay attributable
        ee_path=np.round(ee[keep], 4).tolist() if len(ee) else [],
    )
    record["cause"] = failure_cause(record)
    return record


class RunLog:
    """A JSON-lines file of run records, keyed by ``(method, problem, seed)``.

    Records are appended whole (one ``write`` of one line, flushed and synced). A log damaged by
    a killed writer or a full disk (a cut last line, a line that is not a record) is repaired on
    open: the damaged lines go to ``<log>.damaged`` and the log is rewritten atomically with the
    whole records, with a message saying what was kept; the runs of the damaged lines are run
    again on resume, and a record seen twice is kept once."""

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.records: list[dict[str, Any]] = []
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        text = self.path.read_text(errors="replace")
        damaged: list[str] = []
        seen: set[tuple[str, str, int]] = set()
        duplicates = 0
        for line in text.splitlines():
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                key = self.key(record)
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                damaged.append(line)
                continue
            if key in seen:
                duplicates += 1
                continue
            seen.add(key)
            self.records.append(record)
        if damaged or duplicates or (text and not text.endswith("\n")):
            if damaged:
                with open(f"{self.path}.damaged", "a") as f:
                    f.write("".join(x + "\n" for x in damaged))
            body = "".join(json.dumps(r) + "\n" for r in self.records)
            atomic_write_text(self.path, body)
            print(
                f"{self.path}: repaired: kept {len(self.records)} whole records, moved "
                f"{len(damaged)} damaged line(s) to {self.path.name}.damaged, dropped "
                f"{duplicates} duplicate(s); their runs will be run again"
            )

    @staticmethod
    def key(record: dict[str, Any]) -> tuple[str, str, int]:
        return record["method"], record["problem"], int(record["seed"])

    def done(self) -> set[tuple[str, str, int]]:
        return {self.key(r) for r in self.records}

    def append(self, record: dict[str, Any]) -> None:
        line = json.dumps(record) + "\n"
        with self.path.open("a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.records.append(record)


def run_jobs(
    jobs: Sequence[Job],
    execute: Callable[[str, str, int], dict[str, Any]],
    log: RunLog,
    *,
    backend: Backend = LOCAL,
    desc: str = "runs",
    on_record: Callable[[dict[str, Any]], Iterable[Job]] | None = None,
) -> None:
    """Run ``jobs`` through ``execute(method, problem, seed)`` (a picklable module-level
    function) on ``backend``, appending each record to ``log`` as it finishes (here, in the
    driver, whichever backend ran it); ``on_record`` may return follow-up jobs (e.g. another
    seed until enough successes). A progress bar shows the runs."""
    pending = list(jobs)
    bar = tqdm(total=len(pending), unit="run", desc=desc)
    with executor(backend, execute) as ex:
        while pending or ex.running:
            while pending and ex.running < ex.capacity:
                ex.submit(pending.pop(0))
            record = ex.next_record()
            log.append(record)
            bar.update(1)
            bar.write(
                f"{record['method']} {record['problem']} seed {record['seed']}: "
                f"{record['cause']} ({record['duration']:.1f} s simulated, "
                f"{record['wall_s']:.0f} s wall)"
            )
            more = list(on_record(record)) if on_record else []
            bar.total += len(more)
            bar.refresh()
            pending.extend(more)
    bar.close()

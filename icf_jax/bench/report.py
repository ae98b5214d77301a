"""Report writers shared by the benchmark scripts: device description, Markdown sections."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import re
from pathlib import Path


def device_description() -> str:
    """The JAX device, host CPU and core count, for result tables."""
    import jax

    dev = jax.devices()[0]
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    kind = dev.device_kind if dev.platform != "cpu" else "CPU"
    return f"JAX {jax.__version__} on {dev.platform} ({kind}); host {cpu}, {os.cpu_count()} cores"


def today() -> str:
    return _dt.date.today().isoformat()


def update_section(path: str | os.PathLike[str], key: str, body: str, title: str) -> None:
    """Replace (or append) the block between ``<!-- key:begin -->`` and ``<!-- key:end -->``."""
    path = Path(path)
    text = path.read_text() if path.exists() else f"# {title}\n"
    begin, end = f"<!-- {key}:begin -->", f"<!-- {key}:end -->"
    block = f"{begin}\n{body.strip()}\n{end}"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    text = (
        pattern.sub(lambda _: block, text)
        if pattern.search(text)
        else f"{text.rstrip()}\n\n{block}\n"
    )
    path.write_text(text)


def run_report(command: str, started: float, records: list[dict]) -> dict:
    """The common head of a suite's report: command, device, date, wall times."""
    import time

    return {
        "command": command,
        "device": device_description(),
        "date": today(),
        "wall_s_this_call": time.perf_counter() - started,
        "wall_s_runs": float(sum(r["wall_s"] for r in records)),
    }

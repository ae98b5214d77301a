"""Files written whole or not at all: a temporary file beside the target, then ``os.replace``
(atomic on POSIX), so a killed writer or a full disk never leaves a half-written result."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np


def _atomic(path: str | os.PathLike[str], mode: str, write: Callable[[IO[Any]], object]) -> Path:
    """Call ``write`` on a temporary file beside ``path``, sync it, and rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    return _atomic(path, "w", lambda f: f.write(text))


def atomic_savez(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """``np.savez_compressed(path, **arrays)`` atomically; returns the path."""
    return _atomic(path, "wb", lambda f: np.savez_compressed(f, **arrays))

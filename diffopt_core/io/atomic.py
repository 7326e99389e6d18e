"""Atomic file writes: a reader never sees a half-written file (a temporary file in the same folder, then a rename).

The one way the core writes a file that someone may be reading: exports, bundles, motions, checkpoints,
datasets and previews all go through `write_atomic`.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def write_atomic(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Call `write(tmp)` on a temporary path beside `path`, then rename it into place; on any error the temporary
    file is removed and `path` is left as it was. The temporary name keeps the suffix (some writers choose the
    format by it). Returns `path`."""
    p = Path(path)
    tmp = p.with_name(f".tmp{os.getpid()}.{p.name}")
    try:
        write(tmp)
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)
    return p


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    write_atomic(path, lambda tmp: tmp.write_bytes(data))


def save_npz_atomic(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())

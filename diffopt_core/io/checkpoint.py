"""Model checkpoints as plain dicts of tensors and JSON-able values: written atomically, read with
torch.load(weights_only=True) so that a checkpoint file cannot run code."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from diffopt_core.errors import FormatError
from diffopt_core.io.atomic import write_atomic


def save_blob(path: str | Path, blob: dict[str, Any]) -> None:
    """Write `blob` to `path` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda tmp: torch.save(blob, tmp))


def load_blob(path: str | Path, fmt: str, what: str) -> dict[str, Any]:
    """Read a blob whose "format" is `fmt`; FormatError (naming `what` and the file) otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{what} checkpoint not found", str(path))
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for a corrupt file
        raise FormatError(f"cannot read {what} checkpoint ({type(exc).__name__}: {exc})", str(path)) from exc
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        raise FormatError(f"not a {fmt} checkpoint", str(path))
    return blob

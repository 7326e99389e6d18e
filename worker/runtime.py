"""The pipeline callable a worker runs (`WorkerSettings.pipeline`); its threads come from `diffopt_core.runtime`."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from functools import lru_cache


@lru_cache(maxsize=4)
def load_callable(spec: str) -> Callable:
    """`module:function` -> the function."""
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"pipeline must be 'module:function', got {spec!r}")
    return getattr(importlib.import_module(module), name)

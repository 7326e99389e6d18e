"""Process-level set-up of a job runner: CPU threads and the pipeline callable."""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from functools import lru_cache


def set_torch_threads(n: int) -> None:
    """Limit torch (and BLAS/OpenMP) to the worker's CPU share."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)
    import torch

    torch.set_num_threads(n)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set in this process
        pass


@lru_cache(maxsize=4)
def load_callable(spec: str) -> Callable:
    """`module:function` -> the function."""
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"pipeline must be 'module:function', got {spec!r}")
    return getattr(importlib.import_module(module), name)

"""Process state belongs to the caller: torch's thread count and its global random generator.

Library functions (`fit`, the training loops) take what they need as arguments and leave the process as they
found it: `seeded` draws from torch's global generator under a seed and restores the caller's generator after.
Entry points (the CLIs, the worker) choose the thread count, once, with `set_threads`.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


def set_threads(intra_op: int, inter_op: int | None = None) -> None:
    """Limit this process's torch to `intra_op` threads per operation (and `inter_op` parallel operations, which
    torch accepts only before its first parallel work)."""
    torch.set_num_threads(intra_op)
    if inter_op is not None:
        try:
            torch.set_num_interop_threads(inter_op)
        except RuntimeError:  # already set in this process
            pass


@contextmanager
def threads(intra_op: int) -> Iterator[None]:
    """`intra_op` torch threads inside the block, the caller's count after it."""
    before = torch.get_num_threads()
    torch.set_num_threads(intra_op)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Torch's global generator seeded with `seed` inside the block (module initialisation draws from it); the
    caller's generator state is restored after it."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield

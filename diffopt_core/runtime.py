"""Process state belongs to the caller: torch's thread count, its global random generator, and the console.

Library functions (`fit`, the training loops) take what they need as arguments and leave the process as they
found it: `seeded` draws from torch's global generator under a seed and restores the caller's generator after.
Entry points (the CLIs, the worker) choose the thread count, once, with `set_threads`, and whether the third
party's log noise reaches the console (`quiet_python_noise`, `quiet_console`).
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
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
    """Torch's global generator seeded with `seed` and its deterministic kernels on inside the block, so that the
    same seed gives the same numbers bit for bit at any thread count (with two threads, some CPU kernels' order of
    accumulation varied from run to run, and the fit's steps grew that to 0.1 mm). Module initialisation draws from
    the generator. The caller's generator and setting are restored after the block."""
    deterministic = torch.are_deterministic_algorithms_enabled()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        torch.use_deterministic_algorithms(True)
        try:
            yield
        finally:
            torch.use_deterministic_algorithms(deterministic)


def quiet_python_noise() -> None:
    """Silence the Python-level warnings of the keypoint model's libraries: protobuf's deprecation UserWarning
    (`SymbolDatabase.GetPrototype() is deprecated`) and absl's Python logger below ERROR."""
    warnings.filterwarnings("ignore", message=r"SymbolDatabase\.GetPrototype\(\) is deprecated", category=UserWarning)
    logging.getLogger("absl").setLevel(logging.ERROR)


@contextmanager
def quiet_console() -> Iterator[None]:
    """Inside the block, what native code writes to file descriptor 2 goes to /dev/null: TFLite's "Created
    TensorFlow Lite XNNPACK delegate" line and absl's C++ warnings (MediaPipe writes them there directly; no
    environment variable of theirs silences them). Python's `sys.stderr` (progress bars, warnings, errors) keeps
    writing to the console through a duplicate of the descriptor. Also `quiet_python_noise()`. For a command
    line's run only: in a process whose logging handlers write to descriptor 2 (a Celery worker) it would hide
    them too."""
    quiet_python_noise()
    try:
        ours = sys.stderr.fileno() == 2
    except (AttributeError, OSError, ValueError):  # a captured stream (pytest's capsys) is not descriptor 2
        ours = False
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    console = sys.stderr
    if ours:
        sys.stderr = os.fdopen(os.dup(saved), "w", buffering=1, encoding=console.encoding, errors="backslashreplace")
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        if ours:
            sys.stderr.flush()
        os.dup2(saved, 2)
        if ours:
            sys.stderr.close()
            sys.stderr = console
        os.close(saved)
        os.close(devnull)

"""A worker never outlives the process that started it.

`diffopt serve` names itself in DIFFOPT_PARENT_PID. The worker's main process then asks the kernel for a signal
when that parent dies (prctl PR_SET_PDEATHSIG, Linux) and also polls os.getppid() in a thread (every platform, and
a parent that died before the prctl); either way it makes a cold shutdown (SIGQUIT: Celery stops its pool
processes at once; the job that was running is re-queued by the next worker's recovery). Every pool process asks
for SIGKILL when the worker's main process dies, so a SIGKILL of the main process leaves no pool process behind.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import signal
import sys
import threading

log = logging.getLogger("diffopt.worker")
PARENT_ENV = "DIFFOPT_PARENT_PID"
PR_SET_PDEATHSIG = 1


def set_parent_death_signal(sig: int) -> bool:
    """Ask the kernel to send `sig` to this process when its parent dies; False where prctl is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def expected_parent() -> int | None:
    """The pid `diffopt serve` gave this worker as its parent, or None (a worker started on its own)."""
    raw = os.environ.get(PARENT_ENV, "")
    return int(raw) if raw.isdigit() else None


def _cold_shutdown(parent: int) -> None:
    log.warning("the parent process %d is gone; cold shutdown of worker %d", parent, os.getpid())
    os.kill(os.getpid(), signal.SIGQUIT)


def watch_parent(parent: int, interval_s: float = 1.0) -> threading.Thread:
    """Shut this worker down (cold) once `parent` is no longer its parent; the thread polls os.getppid()."""
    set_parent_death_signal(signal.SIGQUIT)

    def run() -> None:
        while os.getppid() == parent:
            threading.Event().wait(interval_s)
        _cold_shutdown(parent)

    thread = threading.Thread(target=run, name="diffopt-parent-watch", daemon=True)
    thread.start()
    return thread

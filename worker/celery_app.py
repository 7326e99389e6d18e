"""The worker's Celery app: `celery -A worker.celery_app worker --concurrency 1`.

Settings (service.queue plus the worker_* ones here): acks late + reject on worker lost, attempts counted in the database, prefetch 1,
Redis visibility timeout above the hard time limit, soft < hard time limits, child recycling. Each worker main
process runs the reaper (worker.reaper) at start-up and every `reaper_interval_s`, and the same recovery at once
when one of its pool processes dies mid-job. A worker started by `diffopt serve` exits when serve does
(worker.lifeline).
"""

from __future__ import annotations

import logging
import os
import threading

from celery import Celery, signals
from celery.exceptions import WorkerLostError

from service.queue import queue_conf
from worker.settings import WorkerSettings, get_settings

log = logging.getLogger("diffopt.worker")


def worker_conf(settings: WorkerSettings) -> dict[str, object]:
    """The queue's settings plus the consumer's own: prefetch 1, child recycling, no task events."""
    return {**queue_conf(settings), "worker_prefetch_multiplier": 1,
            "worker_max_tasks_per_child": settings.worker_max_tasks_per_child,
            "worker_max_memory_per_child": settings.worker_max_memory_per_child_kb,
            "worker_hijack_root_logger": False, "worker_send_task_events": False}


def create_celery() -> Celery:
    celery = Celery("diffopt-worker")
    celery.conf.update(worker_conf(get_settings()))
    celery.conf.include = ["worker.tasks"]
    return celery


celery = create_celery()


@signals.worker_init.connect
def _preload(**_: object) -> None:
    """Import the heavy modules once in the main process, so each forked child (and its replacement after a
    crash) starts its first job at once."""
    import diffopt_core.fit  # noqa: F401
    import diffopt_core.pipeline  # noqa: F401
    from diffopt_core.body.model import body_for
    from diffopt_core.errors import DiffoptError
    from diffopt_core.jobspec import installed_priors
    from diffopt_core.prior import load_named_prior
    from diffopt_core.runtime import threads

    with threads(1):  # no torch thread pool may exist in a process that forks
        for name in get_settings().body_models:
            try:
                body_for(name, get_settings().body_dir)
            except DiffoptError as exc:  # jobs asking for it fail with this message; the worker still serves
                log.error("body model %r is configured but not usable: %s", name, exc)
        for name in installed_priors():
            load_named_prior(name)


@signals.worker_init.connect
def _watch_parent(**_: object) -> None:
    from worker.lifeline import expected_parent, watch_parent

    parent = expected_parent()
    if parent is not None:
        watch_parent(parent)


@signals.worker_process_init.connect
def _limit_threads(**_: object) -> None:
    import signal

    from diffopt_core.runtime import set_threads
    from worker.lifeline import set_parent_death_signal

    set_parent_death_signal(signal.SIGKILL)  # a pool process dies with the worker's main process
    set_threads(get_settings().torch_threads, inter_op=1)


@signals.task_failure.connect
def _recover_at_once(exception: BaseException | None = None, **_: object) -> None:
    """A pool process died mid-job (SIGKILL, out of memory): re-queue its job now, not at the next reaper pass.
    Celery itself does not re-send it (`task_reject_on_worker_lost` is off), so it is sent once."""
    if not isinstance(exception, WorkerLostError):
        return
    from worker.reaper import recover_lost

    try:
        log.warning("a pool process died mid-job: %s", recover_lost(get_settings()))
    except Exception:
        log.exception("recovery after a lost pool process failed; the reaper retries")


@signals.worker_ready.connect
def _start_threads(**_: object) -> None:
    """The reaper and the webhook delivery, each a thread of the main process (the pool runs the jobs)."""
    from worker.reaper import reap_forever
    from worker.webhooks import deliver_forever

    stop = threading.Event()
    for name, loop in (("diffopt-reaper", reap_forever), ("diffopt-webhooks", deliver_forever)):
        threading.Thread(target=loop, args=(get_settings(), stop), name=name, daemon=True).start()
    celery.conf.diffopt_threads_stop = stop
    log.info("reaper and webhook delivery started in pid %d", os.getpid())


@signals.worker_shutdown.connect
def _stop_threads(**_: object) -> None:
    stop = getattr(celery.conf, "diffopt_threads_stop", None)
    if stop is not None:
        stop.set()

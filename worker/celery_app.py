"""The worker's Celery app: `celery -A worker.celery_app worker --concurrency 1`.

Settings (service.queue plus the worker_* ones here): acks late + reject on worker lost, attempts counted in the database, prefetch 1,
Redis visibility timeout above the hard time limit, soft < hard time limits, child recycling. Each worker main
process runs the reaper (worker.reaper) at start-up and every `reaper_interval_s`.
"""

from __future__ import annotations

import logging
import os
import threading

from celery import Celery, signals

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
    from diffopt_core.prior import load_default_prior
    from diffopt_core.runtime import threads

    with threads(1):  # no torch thread pool may exist in a process that forks
        for name in get_settings().body_models:
            try:
                body_for(name, get_settings().body_dir)
            except DiffoptError as exc:  # jobs asking for it fail with this message; the worker still serves
                log.error("body model %r is configured but not usable: %s", name, exc)
        load_default_prior()


@signals.worker_process_init.connect
def _limit_threads(**_: object) -> None:
    from diffopt_core.runtime import set_threads

    set_threads(get_settings().torch_threads, inter_op=1)


@signals.worker_ready.connect
def _start_reaper(**_: object) -> None:
    from worker.reaper import reap_forever

    stop = threading.Event()
    thread = threading.Thread(target=reap_forever, args=(get_settings(), stop), name="diffopt-reaper", daemon=True)
    thread.start()
    celery.conf.diffopt_reaper_stop = stop
    log.info("reaper started in pid %d", os.getpid())


@signals.worker_shutdown.connect
def _stop_reaper(**_: object) -> None:
    stop = getattr(celery.conf, "diffopt_reaper_stop", None)
    if stop is not None:
        stop.set()

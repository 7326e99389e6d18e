"""The queue: Celery settings shared by the API's minimal client and the worker, and the client that sends a job by
task name (no torch, no task code here; the worker adds its own `worker_*` settings).

Long CPU jobs: acks late (the database counts attempts), prefetch 1, and a Redis visibility timeout above the hard
time limit so an unacked running job is not handed to a second worker. A message only wakes a worker: the worker
claims the oldest queued job of the jobs table, whichever job the message names, and a job that lost its worker is
re-sent by the worker's recovery alone (worker.reaper), not also by Celery (`task_reject_on_worker_lost` off).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from celery import Celery

import service.broker  # noqa: F401  # the embedded broker deletes consumed messages
from service.settings import ServiceSettings

TASK_NAME = "diffopt.run_job"


def transport_options(settings: ServiceSettings) -> dict[str, Any]:
    url = settings.resolved_broker_url
    if url.startswith(("sqla+", "sqlalchemy+")):
        # kombu passes these to create_engine; SQLite waits for the writer lock instead of failing at once.
        return {"connect_args": {"timeout": 30}} if "sqlite" in url else {}
    return {"visibility_timeout": settings.visibility_timeout_s}


def queue_conf(settings: ServiceSettings) -> dict[str, Any]:
    """What the sender and the consumers of the queue must agree on (broker, queue, serialiser, acks, limits)."""
    return {
        "broker_url": settings.resolved_broker_url,
        "broker_connection_retry_on_startup": True,
        "broker_transport_options": transport_options(settings),
        "task_default_queue": settings.task_queue,
        "task_routes": {TASK_NAME: {"queue": settings.task_queue}},
        "task_serializer": "json",
        "accept_content": ["json"],
        "task_ignore_result": True,
        "task_acks_late": True,
        "task_reject_on_worker_lost": False,  # the recovery re-sends a lost job once (worker.reaper)
        "task_acks_on_failure_or_timeout": True,
        "task_soft_time_limit": settings.soft_time_limit_s,
        "task_time_limit": settings.hard_time_limit_s,
    }


@lru_cache(maxsize=4)
def _client(settings: ServiceSettings) -> Celery:
    client = Celery("diffopt-api", set_as_current=False)
    client.conf.update(queue_conf(settings))
    return client


def send_job(settings: ServiceSettings, job_id: str) -> None:
    """Enqueue one job by task name; the only argument is the job id (the row is the truth)."""
    _client(settings).send_task(TASK_NAME, args=[job_id], queue=settings.task_queue)


def queue_size(settings: ServiceSettings) -> int:
    """Messages waiting in the job queue (not those a worker holds)."""
    with _client(settings).connection_for_write() as conn:
        return conn.default_channel.queue_declare(settings.task_queue, durable=True, auto_delete=False).message_count


def ping_broker(settings: ServiceSettings, timeout_s: float = 2.0) -> None:
    """Raise if the broker cannot be reached within `timeout_s`."""
    with _client(settings).connection_for_write() as conn:
        conn.ensure_connection(max_retries=1, interval_start=0, timeout=timeout_s)
        conn.default_channel.queue_declare(settings.task_queue, passive=False, durable=True, auto_delete=False)

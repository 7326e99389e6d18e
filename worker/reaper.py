"""The reaper: jobs whose worker died are re-queued (or failed after the attempt cap), never left `running`;
inputs of ended jobs are removed after the retention time, upload files no job names after a grace period; old
idempotency records are purged."""

from __future__ import annotations

import datetime as dt
import itertools
import logging
import threading
import time
from collections.abc import Sequence

from sqlalchemy import func, select

from service.db.models import FINAL_STATUSES, Job, utcnow
from service.db.retention import purge_idempotency
from service.db.session import session_scope
from service.queue import queue_size, send_job
from service.storage import make_upload_store, remove_stale_staging
from worker.jobstate import end_job, is_lost, lost_message
from worker.settings import WorkerSettings

log = logging.getLogger("diffopt.reaper")


def reap_once(settings: WorkerSettings) -> dict[str, int]:
    """One pass; returns counts of requeued, failed, woken and purged items."""
    counts = {**recover_lost(settings), "inputs_removed": 0, "orphans_removed": 0, "idempotency_purged": 0}
    counts["inputs_removed"] = remove_ended_inputs(settings)
    counts["orphans_removed"] = remove_orphan_uploads(settings, now=time.time())
    with session_scope(settings.resolved_database_url) as s:
        counts["idempotency_purged"] = purge_idempotency(s, settings)
    store = make_upload_store(settings)
    remove_stale_staging(store.staging_dir, older_than_s=6 * 3600, now=time.time())
    return counts


def recover_lost(settings: WorkerSettings) -> dict[str, int]:
    """Re-queue the running jobs whose worker is gone (fail those at the attempt cap), then wake workers for them.
    The one path that re-sends a lost job: the reaper's passes and a worker whose pool process died call it."""
    requeued, failed = [], 0
    with session_scope(settings.resolved_database_url) as s:
        for job in s.scalars(select(Job).where(Job.status == "running").with_for_update(skip_locked=True)):
            if not is_lost(job, settings):
                continue
            if job.attempts >= settings.max_attempts:
                end_job(s, job, "failed", "worker_lost", lost_message(job.attempts, settings.max_attempts))
                failed += 1
            else:  # created_at is kept: the job is again the oldest queued one, so it runs next
                job.status, job.stage, job.worker_pid = "queued", "requeued", None
                requeued.append(job.id)
    for job_id in requeued:
        log.warning("job %s lost its worker; re-queued", job_id)
    return {"requeued": len(requeued), "failed": failed, "woken": wake_queued(settings, requeued)}


def wake_queued(settings: WorkerSettings, first: Sequence[str] = ()) -> int:
    """Send as many messages as there are queued jobs without one (a message only wakes a worker, which claims the
    oldest queued job), naming `first` (just re-queued) before the oldest others. A message a worker lost with
    its process, or that a shutdown put back, is counted where the broker still holds it, so a job is sent once."""
    with session_scope(settings.resolved_database_url) as s:
        queued = int(s.scalar(select(func.count()).select_from(Job).where(Job.status == "queued")) or 0)
        missing = queued - queue_size(settings)
        if missing <= 0:
            return 0
        others = s.scalars(select(Job.id).where(Job.status == "queued", Job.id.not_in(first))
                           .order_by(Job.created_at, Job.id).limit(missing))
        names = [*first, *others][:missing]
    for job_id in names:
        send_job(settings, job_id)
    return len(names)


def remove_ended_inputs(settings: WorkerSettings) -> int:
    cutoff = utcnow() - dt.timedelta(seconds=settings.upload_retention_s)
    store = make_upload_store(settings)
    removed = 0
    with session_scope(settings.resolved_database_url) as s:
        q = select(Job).where(Job.status.in_(FINAL_STATUSES), Job.input_key.is_not(None), Job.finished_at <= cutoff)
        for job in s.scalars(q.limit(500)):
            store.delete(job.input_key)
            job.input_key = None
            removed += 1
    return removed


def remove_orphan_uploads(settings: WorkerSettings, now: float, batch: int = 500) -> int:
    """Remove stored uploads that no job row names and that are older than `orphan_upload_grace_s` (left by a
    request that failed after storing its file, or by an API process killed in between)."""
    store = make_upload_store(settings)
    keys, removed = store.keys_older_than(settings.orphan_upload_grace_s, now), 0
    while old := list(itertools.islice(keys, batch)):  # a batch per query: bounded IN lists
        with session_scope(settings.resolved_database_url) as s:
            known = set(s.scalars(select(Job.input_key).where(Job.input_key.in_(old))))
        for key in old:
            if key not in known:
                log.warning("reaper: removing upload %s, which no job names", key)
                store.delete(key)
                removed += 1
    return removed


def reap_forever(settings: WorkerSettings, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            counts = reap_once(settings)
            if counts["requeued"] or counts["failed"] or counts["woken"]:
                log.warning("reaper: %s", counts)
        except Exception:
            log.exception("reaper pass failed; retrying in %.0f s", settings.reaper_interval_s)
        stop.wait(settings.reaper_interval_s)

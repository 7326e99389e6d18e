"""The reaper: jobs whose worker died are re-queued (or failed after the attempt cap), never left `running`;
inputs of ended jobs are removed after the retention time, upload files no job names after a grace period; old
idempotency records are purged."""

from __future__ import annotations

import datetime as dt
import itertools
import logging
import threading
import time

from sqlalchemy import select

from service.db.models import FINAL_STATUSES, Job, utcnow
from service.db.retention import purge_idempotency
from service.db.session import session_scope
from service.queue import send_job
from service.storage import make_upload_store, remove_stale_staging
from worker.jobstate import end_job, is_lost, lost_message
from worker.settings import WorkerSettings

log = logging.getLogger("diffopt.reaper")


def reap_once(settings: WorkerSettings) -> dict[str, int]:
    """One pass; returns counts of requeued, failed and purged items."""
    counts = {"requeued": 0, "failed": 0, "inputs_removed": 0, "orphans_removed": 0, "idempotency_purged": 0}
    resend: list[str] = []
    with session_scope(settings.resolved_database_url) as s:
        for job in s.scalars(select(Job).where(Job.status == "running").with_for_update(skip_locked=True)):
            if not is_lost(job, settings):
                continue
            if job.attempts >= settings.max_attempts:
                end_job(s, job, "failed", "worker_lost", lost_message(job.attempts, settings.max_attempts))
                counts["failed"] += 1
            else:
                job.status, job.stage, job.worker_pid = "queued", "requeued", None
                resend.append(job.id)
                counts["requeued"] += 1
    for job_id in resend:
        log.warning("job %s lost its worker; re-queued", job_id)
        send_job(settings, job_id)
    counts["inputs_removed"] = remove_ended_inputs(settings)
    counts["orphans_removed"] = remove_orphan_uploads(settings, now=time.time())
    with session_scope(settings.resolved_database_url) as s:
        counts["idempotency_purged"] = purge_idempotency(s, settings)
    store = make_upload_store(settings)
    remove_stale_staging(store.staging_dir, older_than_s=6 * 3600, now=time.time())
    return counts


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
            if counts["requeued"] or counts["failed"]:
                log.warning("reaper: %s", counts)
        except Exception:
            log.exception("reaper pass failed; retrying in %.0f s", settings.reaper_interval_s)
        stop.wait(settings.reaper_interval_s)

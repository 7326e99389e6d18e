"""Webhook delivery, in a thread of each worker's main process (never in a request, never behind a running fit).

Every `webhook_poll_s` the thread looks for ended jobs whose webhook is pending and due, leases one (a
conditional update of `webhook_next_at`, so two workers never deliver the same attempt), POSTs the signed body
(service.webhooks) without following redirects, records the attempt in `webhook_deliveries` and either marks the
webhook delivered (a 2xx), schedules the next attempt (exponential back-off) or marks it failed after
`webhook_max_attempts`. State lives in the database, so a pending delivery survives a restart.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import threading
import time

import httpx
from sqlalchemy import func, or_, select, update

from service.db.models import FINAL_STATUSES, Job, WebhookDelivery, utcnow
from service.db.session import session_scope
from service.webhooks import SIGNATURE_HEADER, TIMESTAMP_HEADER, CallbackRefused, allowed_entry, backoff_s, signature
from worker.settings import WorkerSettings

log = logging.getLogger("diffopt.webhooks")


def body_of(job: Job, attempt: int) -> dict:
    error = {"code": job.error_code, "message": job.error_message or ""} if job.error_code else None
    url = f"/v1/jobs/{job.id}"
    return {"event": f"job.{job.status}", "attempt": attempt, "job": {
        "id": job.id, "status": job.status, "error": error, "attempts": job.attempts,
        "created_at": job.created_at.isoformat(), "finished_at": job.finished_at and job.finished_at.isoformat(),
        "links": {"self": url, "artifacts": url + "/artifacts"}}}


def _lease(settings: WorkerSettings, job_id: str, now: dt.datetime) -> Job | None:
    """Take the job's due delivery for this worker for the length of one attempt, or None if another took it."""
    until = now + dt.timedelta(seconds=settings.webhook_timeout_s + 30)
    with session_scope(settings.resolved_database_url) as s:
        won = s.execute(update(Job).where(Job.id == job_id, Job.webhook_state == "pending",
                                          or_(Job.webhook_next_at.is_(None), Job.webhook_next_at <= now))
                        .values(webhook_next_at=until)).rowcount
        return s.get(Job, job_id) if won else None


def post(settings: WorkerSettings, url: str, event: str, delivery_id: str, body: bytes) -> tuple[int | None, str | None]:
    """One POST; (status code, None) when answered, (None, error) when not."""
    stamp = int(time.time())
    headers = {"Content-Type": "application/json", "User-Agent": "diffopt-webhook/1", "X-DiffOpt-Event": event,
               "X-DiffOpt-Delivery": delivery_id, TIMESTAMP_HEADER: str(stamp),
               SIGNATURE_HEADER: signature(settings.webhook_secret or "", stamp, body)}
    try:
        r = httpx.post(url, content=body, headers=headers, timeout=settings.webhook_timeout_s, follow_redirects=False)
    except httpx.HTTPError as exc:
        return None, f"{exc.__class__.__name__}: {exc}"[:500]
    return r.status_code, None if r.is_success else f"HTTP {r.status_code}"


def deliver(settings: WorkerSettings, job_id: str) -> str | None:
    """Attempt the job's webhook once if it is due; returns its new state, or None if it was not ours to send."""
    now = utcnow()
    job = _lease(settings, job_id, now)
    if job is None:
        return None
    with session_scope(settings.resolved_database_url) as s:
        attempt = 1 + int(s.scalar(select(func.count()).where(WebhookDelivery.job_id == job_id)) or 0)
    event = f"job.{job.status}"
    started = time.monotonic()
    try:
        allowed_entry(job.callback_url or "", settings)  # the operator may have narrowed the list since
        code, error = post(settings, job.callback_url or "", event, f"{job.id}.{event}",
                           json.dumps(body_of(job, attempt), separators=(",", ":")).encode())
    except CallbackRefused as exc:
        code, error = None, f"not sent: {exc}"
    ok = code is not None and 200 <= code < 300
    if ok:
        state, next_at = "delivered", None
    elif attempt >= settings.webhook_max_attempts or (error or "").startswith("not sent"):
        state, next_at = "failed", None
    else:
        state, next_at = "pending", utcnow() + dt.timedelta(seconds=backoff_s(attempt, settings))
    with session_scope(settings.resolved_database_url) as s:
        s.add(WebhookDelivery(job_id=job_id, attempt=attempt, event=event, attempted_at=now, status_code=code,
                              error=error, duration_ms=round(1000 * (time.monotonic() - started), 1)))
        s.execute(update(Job).where(Job.id == job_id).values(webhook_state=state, webhook_next_at=next_at))
    log.log(logging.INFO if ok else logging.WARNING, "webhook of job %s, attempt %d: %s -> %s",
            job_id, attempt, code or error, state)
    return state


def deliver_due(settings: WorkerSettings, limit: int = 20) -> int:
    """Attempt every due webhook (at most `limit`); returns how many were attempted here."""
    now = utcnow()
    with session_scope(settings.resolved_database_url) as s:
        due = list(s.scalars(select(Job.id).where(
            Job.webhook_state == "pending", Job.status.in_(FINAL_STATUSES),
            or_(Job.webhook_next_at.is_(None), Job.webhook_next_at <= now)).order_by(Job.finished_at).limit(limit)))
    return sum(deliver(settings, job_id) is not None for job_id in due)


def deliver_forever(settings: WorkerSettings, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            deliver_due(settings)
        except Exception:
            log.exception("webhook pass failed; retrying in %.0f s", settings.webhook_poll_s)
        stop.wait(settings.webhook_poll_s)

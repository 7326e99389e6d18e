"""Job repository used by the routes: serialisation, listing with cursors, quotas, cancel."""

from __future__ import annotations

import base64
import binascii
import datetime as dt
import json
import re
from collections.abc import Sequence

from sqlalchemy import Connection, Row, and_, bindparam, case, func, or_, select, update
from sqlalchemy.orm import Session

from app.problems import NotFound, Unprocessable
from app.schemas import (ArtifactRead, InputRead, JobError, JobOptions, JobRead, WebhookDeliveryRead,
                         WebhookRead)
from service.db.models import ACTIVE_STATUSES, ApiKey, Artifact, Job, WebhookDelivery, utcnow


JOB_ID_RE = re.compile(r"[0-9a-f]{32}")


def job_url(job_id: str) -> str:
    return f"/v1/jobs/{job_id}"


def queue_position(session: Session, job: Job) -> int | None:
    """Queued jobs ahead of `job` (None unless it is queued): a range scan of ix_jobs_status_created (status,
    created_at <= the job's), so it costs the queued jobs ahead, not the table; the id only breaks equal times."""
    if job.status != "queued":
        return None
    ahead = select(func.count()).select_from(Job).where(
        Job.status == "queued", Job.created_at <= job.created_at,
        or_(Job.created_at < job.created_at, Job.id < job.id))
    return int(session.scalar(ahead) or 0)


def eta_now(job: Job) -> float | None:
    """The worker's estimate of the seconds left, less the time since it was written (a running job only)."""
    if job.status != "running" or job.eta_s is None or job.heartbeat_at is None:
        return None
    return round(max(0.0, job.eta_s - (utcnow() - job.heartbeat_at).total_seconds()), 1)


def to_read(session: Session, job: Job, with_position: bool = True) -> JobRead:
    position = queue_position(session, job) if with_position else None
    return job_read(job, position, job.webhook_deliveries if job.callback_url else ())


def job_read(job: Job | Row, position: int | None, deliveries: Sequence[WebhookDelivery | Row]) -> JobRead:
    """The JSON of a job, from its ORM object or a row of the jobs table (same attribute names)."""
    error = JobError(code=job.error_code, message=job.error_message or "") if job.error_code else None
    return JobRead(
        id=job.id, status=job.status, stage=job.stage, progress=round(100.0 * job.progress, 2), eta_s=eta_now(job),
        frames=job.frames, queue_position=position,
        attempts=job.attempts, options=JobOptions(**job.options),
        input=InputRead(kind=job.input_kind, name=job.input_name, size=job.input_size, sha256=job.input_sha256,
                        info=job.input_info),
        error=error, created_at=job.created_at, started_at=job.started_at, finished_at=job.finished_at,
        webhook=webhook_read(job, deliveries), links={"self": job_url(job.id),
                                                      "artifacts": job_url(job.id) + "/artifacts",
                                                      "cancel": job_url(job.id) + "/cancel"})


def webhook_read(job: Job | Row, deliveries: Sequence[WebhookDelivery | Row]) -> WebhookRead | None:
    if not job.callback_url:
        return None
    reads = [WebhookDeliveryRead(attempt=d.attempt, event=d.event, at=d.attempted_at, status_code=d.status_code,
                                 error=d.error, duration_ms=d.duration_ms) for d in deliveries]
    return WebhookRead(url=job.callback_url, state=job.webhook_state or "pending", deliveries=reads,
                       next_attempt_at=job.webhook_next_at if job.webhook_state == "pending" else None)


# The poll, prepared once: one query on the primary key with the owner in the WHERE clause, and the queue
# position as a correlated COUNT over ix_jobs_status_created evaluated only for a queued job.
_JOBS, _AHEAD, _DELIVERIES = Job.__table__, Job.__table__.alias("ahead"), WebhookDelivery.__table__
_POSITION = select(func.count()).select_from(_AHEAD).where(
    _AHEAD.c.status == "queued", _AHEAD.c.created_at <= _JOBS.c.created_at,
    or_(_AHEAD.c.created_at < _JOBS.c.created_at, _AHEAD.c.id < _JOBS.c.id)).scalar_subquery()
POLL = select(_JOBS, case((_JOBS.c.status == "queued", _POSITION), else_=None).label("queue_position")).where(
    _JOBS.c.id == bindparam("job_id"), _JOBS.c.owner_id == bindparam("owner_id"))
DELIVERIES = select(_DELIVERIES).where(_DELIVERIES.c.job_id == bindparam("job_id")).order_by(_DELIVERIES.c.attempt)


def poll_job(conn: Connection, owner_id: int, job_id: str) -> dict:
    """GET /v1/jobs/{id} as JSON, or 404 (another key's job too): the ORM-free path every poll takes."""
    row = conn.execute(POLL, {"job_id": job_id, "owner_id": owner_id}).one_or_none() \
        if JOB_ID_RE.fullmatch(job_id) else None  # no query for a malformed id
    if row is None:
        raise NotFound(f"no job {job_id!r}")
    deliveries = conn.execute(DELIVERIES, {"job_id": job_id}).all() if row.callback_url else ()
    return job_read(row, row.queue_position, deliveries).model_dump(mode="json")


def get_owned(session: Session, owner: ApiKey, job_id: str) -> Job:
    """The job, or 404 when it does not exist or belongs to another key (never 403)."""
    job = session.get(Job, job_id) if JOB_ID_RE.fullmatch(job_id) else None  # no query for a malformed id
    if job is None or job.owner_id != owner.id:
        raise NotFound(f"no job {job_id!r}")
    return job


def active_count(session: Session, owner: ApiKey) -> int:
    q = select(func.count()).select_from(Job).where(Job.owner_id == owner.id, Job.status.in_(ACTIVE_STATUSES))
    return int(session.scalar(q) or 0)


def lock_owner(session: Session, owner: ApiKey) -> None:
    """Hold the key's row until the transaction ends, so counting its active jobs and inserting one is atomic: a
    no-op UPDATE as the transaction's first statement takes PostgreSQL's row lock and SQLite's write lock (a
    SELECT ... FOR UPDATE would take no lock on SQLite). A concurrent admission for the key waits here."""
    session.execute(update(ApiKey).where(ApiKey.id == owner.id).values(name=ApiKey.name))


def encode_cursor(job: Job) -> str:
    raw = json.dumps([job.created_at.isoformat(), job.id]).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def decode_cursor(cursor: str) -> tuple[dt.datetime, str]:
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4))
        created, job_id = json.loads(raw)
        when = dt.datetime.fromisoformat(created)
        if when.tzinfo is None or not isinstance(job_id, str) or not JOB_ID_RE.fullmatch(job_id):
            raise ValueError  # a job id is 32 hex digits: nothing else (a NUL, say) may reach the query
        return when, job_id
    except (binascii.Error, ValueError, TypeError, UnicodeDecodeError):
        raise Unprocessable(f"invalid cursor {cursor[:80]!r} (at most 512 characters): pass a `next_cursor` "
                            "from an earlier page") from None


def list_jobs(session: Session, owner: ApiKey, statuses: list[str], limit: int,
              cursor: str | None) -> tuple[list[Job], str | None]:
    q = select(Job).where(Job.owner_id == owner.id)
    if statuses:
        q = q.where(Job.status.in_(statuses))
    if cursor:
        when, job_id = decode_cursor(cursor)
        q = q.where(or_(Job.created_at < when, and_(Job.created_at == when, Job.id < job_id)))
    rows = list(session.scalars(q.order_by(Job.created_at.desc(), Job.id.desc()).limit(limit + 1)))
    nxt = encode_cursor(rows[limit - 1]) if len(rows) > limit else None
    return rows[:limit], nxt


def request_cancel(session: Session, job: Job) -> bool:
    """Cancel: a queued job ends at once, a running one at its next check point. Returns True if it ended now."""
    now = utcnow()
    ended = session.execute(
        update(Job).where(Job.id == job.id, Job.status == "queued")
        .values(status="canceled", cancel_requested=True, finished_at=now, error_code="canceled",
                error_message="canceled by the owner before it started")).rowcount
    if not ended:
        session.execute(update(Job).where(Job.id == job.id, Job.status == "running").values(cancel_requested=True))
    session.commit()
    session.refresh(job)
    return bool(ended)


def artifact_read(job_id: str, art: Artifact) -> ArtifactRead:
    return ArtifactRead(name=art.name, media_type=art.media_type, size=art.size, sha256=art.sha256,
                        etag=f'"{art.sha256}"', url=f"{job_url(job_id)}/artifacts/{art.name}")

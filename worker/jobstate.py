"""State transitions of a job row, as the worker sees them. Every write is conditional on the row still being
this worker's (status running, same host and pid), so a reaped or canceled job is never overwritten."""

from __future__ import annotations

import hashlib
import os
import socket
from dataclasses import dataclass

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from diffopt_core.pipeline import ArtifactFile
from service.db.models import Artifact, ArtifactBlob, Job, utcnow
from worker.settings import WorkerSettings

HOST = socket.gethostname()


@dataclass(frozen=True)
class Claim:
    job_id: str
    attempt: int
    input_key: str
    options: dict


def pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def is_lost(job: Job, settings: WorkerSettings) -> bool:
    """A running job whose worker is gone: same host and dead pid, or a heartbeat older than the timeout."""
    if job.status != "running":
        return False
    if job.worker_host == HOST and not pid_alive(job.worker_pid):
        return True
    beat = job.heartbeat_at or job.started_at
    return beat is None or (utcnow() - beat).total_seconds() > settings.heartbeat_timeout_s


def lost_message(attempts: int, limit: int) -> str:
    return (f"the worker running this job died {attempts} times (limit {limit}); the job may need more memory "
            "or time than a worker has")


def end_job(session: Session, job: Job, status: str, code: str | None, message: str | None) -> None:
    job.status, job.error_code, job.error_message, job.finished_at = status, code, message, utcnow()
    job.worker_pid, job.eta_s = None, None


def claim(session: Session, job_id: str, settings: WorkerSettings) -> Claim | None:
    """Mark the job running for this process, or return None (ended, running elsewhere, attempts used up)."""
    job = session.scalar(select(Job).where(Job.id == job_id).with_for_update())
    if job is None or job.status in ("succeeded", "failed", "canceled"):
        return None
    if job.cancel_requested:
        end_job(session, job, "canceled", "canceled", "canceled by the owner")
        session.commit()
        return None
    if job.status == "running" and not is_lost(job, settings):
        return None
    if job.attempts >= settings.max_attempts:
        end_job(session, job, "failed", "worker_lost", lost_message(job.attempts, settings.max_attempts))
        session.commit()
        return None
    now, attempt = utcnow(), job.attempts + 1
    won = session.execute(
        update(Job).where(Job.id == job_id, Job.status == job.status, Job.attempts == job.attempts)
        .values(status="running", attempts=attempt, started_at=now, heartbeat_at=now, worker_host=HOST,
                worker_pid=os.getpid(), stage="starting", progress=0.0, eta_s=None, error_code=None,
                error_message=None)
    ).rowcount
    session.commit()
    if not won:
        return None
    return Claim(job_id, attempt, job.input_key or "", dict(job.options))


def claim_next(session: Session, settings: WorkerSettings, batch: int = 8, rounds: int = 64) -> Claim | None:
    """Claim the oldest queued job: a message only wakes a worker, the jobs table orders the work, so a job that
    lost its worker and was re-queued runs before the jobs submitted after it (on every broker). Every claim that
    fails ends its job or lost a race to another worker, so each round sees other rows; `rounds` only bounds it."""
    for _ in range(rounds):
        ids = list(session.scalars(select(Job.id).where(Job.status == "queued")
                                   .order_by(Job.created_at, Job.id).limit(batch)))
        session.rollback()
        if not ids:
            return None
        for job_id in ids:  # another worker may win one, or it was canceled or used up: try the next
            got = claim(session, job_id, settings)
            if got is not None:
                return got
    return None


def _mine(job_id: str):  # noqa: ANN202
    return (Job.id == job_id, Job.status == "running", Job.worker_host == HOST, Job.worker_pid == os.getpid())


def heartbeat(session: Session, job_id: str, stage: str | None, fraction: float, frames: int | None,
              eta_s: float | None = None) -> tuple[bool, bool]:
    """Write progress and the estimate of the seconds left; returns (still ours, cancel requested)."""
    values = {"heartbeat_at": utcnow(), "progress": min(max(fraction, 0.0), 1.0), "eta_s": eta_s}
    if stage:
        values["stage"] = stage
    if frames:
        values["frames"] = frames
    ours = session.execute(update(Job).where(*_mine(job_id)).values(**values)).rowcount == 1
    session.commit()
    cancel = bool(session.scalar(select(Job.cancel_requested).where(Job.id == job_id)))
    session.rollback()
    return ours, cancel


def finish(session: Session, job_id: str, status: str, code: str | None = None, message: str | None = None,
           artifacts: list[ArtifactFile] = ()) -> bool:
    """Record the outcome (and the artifacts, in the same transaction); False if the job is no longer ours."""
    job = session.scalar(select(Job).where(*_mine(job_id)).with_for_update())
    if job is None:
        session.rollback()
        return False
    for art in artifacts:
        data = art.path.read_bytes()
        digest = hashlib.sha256(data).hexdigest()
        if session.get(ArtifactBlob, digest) is None:  # content-addressed: identical files are stored once
            session.add(ArtifactBlob(key=digest, size=len(data), data=data))
            session.flush()
        session.add(Artifact(job_id=job_id, name=art.name, media_type=art.media_type, size=len(data),
                             sha256=digest, storage_key=digest))
        session.flush()
    end_job(session, job, status, code, message)
    if status == "succeeded":
        job.progress, job.stage = 1.0, "done"
    session.commit()
    return True

"""What the service deletes after its retention time (the worker's reaper calls these)."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import delete
from sqlalchemy.orm import Session

from service.db.models import IdempotencyRecord, utcnow
from service.settings import ServiceSettings


def purge_idempotency(session: Session, settings: ServiceSettings) -> int:
    """Delete Idempotency-Key records older than `idempotency_ttl_s`; returns how many."""
    cutoff = utcnow() - dt.timedelta(seconds=settings.idempotency_ttl_s)
    n = session.execute(delete(IdempotencyRecord).where(IdempotencyRecord.created_at < cutoff)).rowcount
    return int(n or 0)

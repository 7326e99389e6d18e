"""API keys: `dk_<prefix>_<secret>`, random 256-bit secrets stored only as SHA-256 hashes.

A fast hash is right here (unlike passwords): the secrets are uniformly random, so there is nothing to guess.

Each API process keeps the keys it has seen in a small cache (hash -> row) for `key_cache_ttl_s` (5 s): a poll
needs no query to authenticate, and a key revoked by `diffopt keys revoke` (any process) is refused within that
TTL. Unknown keys are never cached, so a flood of wrong keys cannot fill it.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
import time

from fastapi import Request, Security
from fastapi.concurrency import run_in_threadpool
from fastapi.security import APIKeyHeader
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.problems import Unauthorized
from service.db.models import ApiKey
from service.db.session import get_sessionmaker

KEY_HEADER = "X-API-Key"


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(session: Session, name: str) -> tuple[ApiKey, str]:
    """Store a new key for `name`; returns the row and the only copy of the plaintext key."""
    name = name.strip()
    if not name or len(name) > 100:
        raise ValueError("key name must be 1-100 characters")
    prefix = secrets.token_hex(4)
    key = f"dk_{prefix}_{secrets.token_urlsafe(32)}"
    row = ApiKey(name=name, prefix=prefix, key_hash=hash_key(key))
    session.add(row)
    session.flush()
    return row, key


def lookup_key(session: Session, key: str) -> ApiKey | None:
    digest = hash_key(key)
    row = session.scalar(select(ApiKey).where(ApiKey.key_hash == digest, ApiKey.revoked_at.is_(None)))
    if row is None or not hmac.compare_digest(row.key_hash, digest):
        return None
    return row


class KeyCache:
    """Key hash -> its (detached, read-only) row, each entry valid for `ttl_s` seconds from its lookup."""

    def __init__(self, ttl_s: float, max_entries: int = 10_000) -> None:
        self.ttl_s, self.max_entries = ttl_s, max_entries
        self._rows: dict[str, tuple[float, ApiKey]] = {}
        self._lock = threading.Lock()

    def get(self, digest: str) -> ApiKey | None:
        hit = self._rows.get(digest)
        if hit is None or hit[0] <= time.monotonic():
            return None
        return hit[1]

    def put(self, digest: str, row: ApiKey) -> None:
        if self.ttl_s <= 0:
            return
        with self._lock:
            if len(self._rows) >= self.max_entries:
                now = time.monotonic()
                self._rows = {d: e for d, e in self._rows.items() if e[0] > now}
                if len(self._rows) >= self.max_entries:
                    self._rows.clear()
            self._rows[digest] = (time.monotonic() + self.ttl_s, row)


def _lookup_fresh(url: str, key: str) -> ApiKey | None:
    with get_sessionmaker(url)() as session:  # closed in this thread: the row stays usable (detached)
        return lookup_key(session, key)


API_KEY_HEADER = APIKeyHeader(name=KEY_HEADER, auto_error=False,
                              description="created with `diffopt keys create --name NAME`")


async def require_key(request: Request, key: str | None = Security(API_KEY_HEADER)) -> ApiKey:
    """The caller's key, or 401 (no key, unknown key, revoked key). A cached key costs no query and no thread."""
    if not key:
        raise Unauthorized(f"send your API key in the {KEY_HEADER} header", headers={"WWW-Authenticate": "ApiKey"})
    cache: KeyCache = request.app.state.key_cache
    digest = hash_key(key)
    row = cache.get(digest)
    if row is None:
        row = await run_in_threadpool(_lookup_fresh, request.app.state.settings.resolved_database_url, key)
        if row is None:
            raise Unauthorized("the API key is not valid (unknown or revoked)",
                               headers={"WWW-Authenticate": "ApiKey"})
        cache.put(digest, row)
    return row

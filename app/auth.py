"""API keys: `dk_<prefix>_<secret>`, random 256-bit secrets stored only as SHA-256 hashes.

A fast hash is right here (unlike passwords): the secrets are uniformly random, so there is nothing to guess.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from fastapi import Depends, Security
from fastapi.security import APIKeyHeader
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.deps import get_session
from app.problems import Unauthorized
from service.db.models import ApiKey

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


API_KEY_HEADER = APIKeyHeader(name=KEY_HEADER, auto_error=False,
                              description="created with `diffopt keys create --name NAME`")


def require_key(key: str | None = Security(API_KEY_HEADER), session: Session = Depends(get_session)) -> ApiKey:
    """The caller's key, or 401 (no key, unknown key, revoked key)."""
    if not key:
        raise Unauthorized(f"send your API key in the {KEY_HEADER} header", headers={"WWW-Authenticate": "ApiKey"})
    row = lookup_key(session, key)
    session.close()  # the row stays usable (detached); the connection goes back to the pool now
    if row is None:
        raise Unauthorized("the API key is not valid (unknown or revoked)", headers={"WWW-Authenticate": "ApiKey"})
    return row

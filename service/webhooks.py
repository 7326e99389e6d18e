"""Webhooks, the parts the API and the worker share: which callback URLs are allowed, the signed body, back-off.

A job may name a `callback_url`; when the job ends (succeeded, failed, canceled) a worker POSTs a JSON body to it,
signed with HMAC-SHA256 over `"<timestamp>.<raw body>"` with the operator's `webhook_secret`:

    X-DiffOpt-Timestamp: 1767000000                    (Unix seconds; a receiver refuses old ones: no replay)
    X-DiffOpt-Signature: sha256=<hex digest>
    X-DiffOpt-Event: job.succeeded                     X-DiffOpt-Delivery: <job id>.<event> (same on retries)

Only hosts on the operator's `webhook_allowed_hosts` are ever called, and redirects are not followed.
"""

from __future__ import annotations

import hashlib
import hmac
from urllib.parse import urlsplit

from service.settings import ServiceSettings

SIGNATURE_HEADER = "X-DiffOpt-Signature"
TIMESTAMP_HEADER = "X-DiffOpt-Timestamp"
MAX_URL_LENGTH = 2048


class CallbackRefused(ValueError):
    """A callback URL that may not be called; the message says which rule it breaks."""


def allowed_entry(url: str, settings: ServiceSettings) -> str:
    """The allowlist entry that admits `url`, or CallbackRefused naming the rule it breaks."""
    if len(url) > MAX_URL_LENGTH:
        raise CallbackRefused(f"callback_url is longer than {MAX_URL_LENGTH} characters")
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        raise CallbackRefused(f"callback_url is not a valid URL: {exc}") from None
    if parts.scheme not in ("http", "https"):
        raise CallbackRefused(f"callback_url must be an http:// or https:// URL, not {parts.scheme or 'none'!r}")
    host = (parts.hostname or "").lower().rstrip(".")
    if not host or parts.username is not None or parts.password is not None:
        raise CallbackRefused("callback_url must name a host and no user or password")
    if not settings.webhook_allowed_hosts:
        raise CallbackRefused("webhooks are not enabled on this server (its webhook_allowed_hosts is empty)")
    for entry in settings.webhook_allowed_hosts:
        name, _, entry_port = entry.lower().partition(":")
        if entry_port and str(port or (443 if parts.scheme == "https" else 80)) != entry_port:
            continue
        if host == name or (name.startswith("*.") and host.endswith(name[1:])):
            return entry
    raise CallbackRefused(f"callback_url host {host!r}{f' port {port}' if port else ''} is not in the "
                          f"server's webhook_allowed_hosts ({', '.join(settings.webhook_allowed_hosts)})")


def signature(secret: str, timestamp: int, body: bytes) -> str:
    """The X-DiffOpt-Signature value: `sha256=` + HMAC-SHA256(secret, b"<timestamp>." + body) in hex."""
    mac = hmac.new(secret.encode(), f"{timestamp}.".encode() + body, hashlib.sha256)
    return "sha256=" + mac.hexdigest()


def verify(secret: str, timestamp: int, body: bytes, header: str, now: float, tolerance_s: float = 300.0) -> bool:
    """What a receiver checks: the signature matches and the timestamp is recent (a replayed body is refused)."""
    return abs(now - timestamp) <= tolerance_s and hmac.compare_digest(signature(secret, timestamp, body), header)


def backoff_s(failed_attempts: int, settings: ServiceSettings) -> float:
    """Wait before the next delivery after `failed_attempts` failures: base, 2 base, 4 base, ... up to the cap."""
    return min(settings.webhook_backoff_s * 2 ** max(failed_attempts - 1, 0), settings.webhook_backoff_max_s)

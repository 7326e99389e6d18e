"""Admission of a new job: options parsing, Idempotency-Key records, quotas, validation, queueing.

Order of a POST /v1/jobs: auth -> Idempotency-Key lookup (409 while in flight) -> per-key cap (429) ->
stream the upload to staging (413 past the cap) -> same key + other payload: 422, same payload: replay ->
options (422) -> content checks (415/422) -> move into the upload store -> under the key's row lock: the cap again
(429) and the insert, commit (a failure removes the stored file) -> send the task.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from pydantic import ValidationError
from sqlalchemy import delete, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.problems import Conflict, IdempotencyMismatch, InvalidInput, TooManyJobs, Unprocessable
from app.schemas import JobOptions
from app.settings import ApiSettings
from diffopt_core.jobspec import EXPORT_TOOLS, installed_priors, prior_usable
from service.db.models import ApiKey, IdempotencyRecord, Job, utcnow
from service.webhooks import CallbackRefused, allowed_entry

OPTION_NAMES = tuple(JobOptions.model_fields)
LIST_OPTIONS = ("exports",)
CALLBACK_FIELD = "callback_url"
"""A form field beside the options: where the job's webhook goes (not a pipeline option)."""


def check_body_model(name: str, settings: ApiSettings) -> None:
    """422 unless the workers have the body model (`settings.body_models`)."""
    if name not in settings.body_models:
        raise Unprocessable(f"body_model {name!r} is not installed on this server; available: "
                            f"{', '.join(settings.body_models)}",
                            errors=[{"loc": ["body", "body_model"], "msg": "unknown body model"}])


def check_prior(name: str) -> None:
    """422 unless this server may run the prior (`jobspec.prior_usable`)."""
    if not prior_usable(name):
        raise Unprocessable(f"prior {name!r} is not installed on this server; available: "
                            f"{', '.join(installed_priors())}",
                            errors=[{"loc": ["body", "prior"], "msg": "prior not installed"}])


def parse_callback(fields: dict[str, list[str]], settings: ApiSettings) -> str | None:
    """The job's `callback_url` form field, or None; 422 naming the field and the allowlist rule it breaks."""
    raw = [v.strip() for v in fields.get(CALLBACK_FIELD, []) if v.strip()]
    if not raw:
        return None
    try:
        if len(raw) > 1:
            raise CallbackRefused(f"callback_url given {len(raw)} times")
        allowed_entry(raw[0], settings)
    except CallbackRefused as exc:
        raise Unprocessable(str(exc), errors=[{"loc": ["body", CALLBACK_FIELD], "msg": str(exc)}],
                            allowed_hosts=list(settings.webhook_allowed_hosts)) from None
    return raw[0]


def check_export_tools(exports: list[str], settings: ApiSettings) -> None:
    """422 naming the program when an export needs one the workers do not have (fbx: blender)."""
    missing = {e: EXPORT_TOOLS[e] for e in exports
               if e in EXPORT_TOOLS and not settings.has_export_tool(EXPORT_TOOLS[e])}
    if missing:
        what = ", ".join(f"{e} needs {tool}" for e, tool in missing.items())
        raise Unprocessable(f"export(s) {', '.join(missing)} unavailable on this server: {what}, which is not "
                            f"installed; ask without them, or install it on the workers (docs/exports.md)",
                            errors=[{"loc": ["body", "exports"], "msg": f"{e} needs {tool}, not installed"}
                                    for e, tool in missing.items()])


def parse_options(fields: dict[str, list[str]]) -> JobOptions:
    """Options from form fields and/or one JSON field `options`; unknown names and bad values: 422."""
    fields = {k: v for k, v in fields.items() if k != CALLBACK_FIELD}
    unknown = sorted(set(fields) - set(OPTION_NAMES) - {"options"})
    if unknown:
        raise Unprocessable(f"unknown option(s): {', '.join(unknown)}; accepted: {', '.join(OPTION_NAMES)}",
                            errors=[{"loc": ["body", u], "msg": "unknown option"} for u in unknown])
    with_nul = sorted(name for name, vals in fields.items() if any("\x00" in v for v in vals))
    if with_nul:
        raise Unprocessable(f"form field(s) {', '.join(with_nul)} contain a NUL character (U+0000); none may",
                            errors=[{"loc": ["body", n], "msg": "NUL character"} for n in with_nul])
    values: dict[str, Any] = {}
    if "options" in fields:
        if len(fields["options"]) != 1:
            raise Unprocessable("send at most one `options` JSON field")
        try:
            values = json.loads(fields["options"][0])
        except json.JSONDecodeError as exc:
            raise Unprocessable(f"the `options` field is not valid JSON: {exc}") from None
        if not isinstance(values, dict):
            raise Unprocessable("the `options` field must be a JSON object")
    for name in OPTION_NAMES:
        raw = [v for v in fields.get(name, []) if v.strip() != ""]
        if not raw:
            continue
        if name in values:
            raise Unprocessable(f"option {name!r} given both as a form field and in `options`")
        if name not in LIST_OPTIONS and len(raw) > 1:
            raise Unprocessable(f"option {name!r} given {len(raw)} times")
        values[name] = [p for v in raw for p in v.split(",")] if name in LIST_OPTIONS else raw[0]
    try:
        return JobOptions(**values)
    except ValidationError as exc:
        errors = [{"loc": ["body", *map(str, e["loc"])], "msg": e["msg"]} for e in exc.errors()]
        detail = "; ".join(f"{'.'.join(e['loc'][1:]) or 'options'}: {e['msg']}" for e in errors)
        raise Unprocessable(f"invalid options: {detail}", errors=errors) from None
    except TypeError as exc:
        raise Unprocessable(f"invalid options: {exc}") from None


def request_hash(file_sha256: str, fields: dict[str, list[str]]) -> str:
    canonical = json.dumps({"file": file_sha256, "fields": {k: fields[k] for k in sorted(fields)}}, sort_keys=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


def claim_idempotency(session: Session, owner: ApiKey, key: str, settings: ApiSettings) -> IdempotencyRecord | None:
    """Return a finished record to compare/replay, or None after inserting our in-flight record (409 if taken)."""
    if not 1 <= len(key) <= 255 or "\x00" in key:
        raise Unprocessable("Idempotency-Key must be 1-255 characters, none of them NUL (U+0000)")
    now = utcnow()
    rec = session.scalar(select(IdempotencyRecord).where(IdempotencyRecord.owner_id == owner.id,
                                                         IdempotencyRecord.key == key))
    if rec is not None:
        age = (now - rec.created_at).total_seconds()
        expired = age > (settings.idempotency_in_flight_s if rec.state == "in_flight" else settings.idempotency_ttl_s)
        if not expired:
            if rec.state == "in_flight":
                raise Conflict("a request with this Idempotency-Key is still being processed; retry later",
                               headers={"Retry-After": "5"})
            return rec
        session.delete(rec)
        session.commit()
    session.add(IdempotencyRecord(owner_id=owner.id, key=key, state="in_flight"))
    try:
        session.commit()
    except IntegrityError:
        session.rollback()
        raise Conflict("a request with this Idempotency-Key is still being processed; retry later",
                       headers={"Retry-After": "5"}) from None
    return None


def release_idempotency(session: Session, owner: ApiKey, key: str) -> None:
    session.rollback()
    session.execute(delete(IdempotencyRecord).where(IdempotencyRecord.owner_id == owner.id,
                                                    IdempotencyRecord.key == key,
                                                    IdempotencyRecord.state == "in_flight"))
    session.commit()


def check_replay(rec: IdempotencyRecord, digest: str) -> None:
    if rec.request_hash != digest:
        raise IdempotencyMismatch("this Idempotency-Key was used with a different file or options; use a new key")


def check_quota(session: Session, owner: ApiKey, settings: ApiSettings, active: int) -> None:
    if active >= settings.max_active_jobs_per_key:
        raise TooManyJobs(f"this key already has {active} queued or running jobs (limit "
                          f"{settings.max_active_jobs_per_key}); retry when one has finished",
                          headers={"Retry-After": str(settings.retry_after_s)},
                          limit=settings.max_active_jobs_per_key)


def check_not_empty(size: int, has_file: bool) -> None:
    if not has_file:
        raise Unprocessable("the multipart body has no `file` part (a video or a track bundle .npz)",
                            errors=[{"loc": ["body", "file"], "msg": "field required"}])
    if size == 0:
        raise InvalidInput("the uploaded file is empty (0 bytes)", reason="empty-file")


def new_job(owner: ApiKey, options: JobOptions, kind: str, name: str, size: int, sha256: str, key: str,
            info: dict[str, Any], job_id: str, callback_url: str | None = None) -> Job:
    return Job(id=job_id, owner_id=owner.id, status="queued", progress=0.0, attempts=0, options=options.model_dump(),
               input_kind=kind, input_name=name, input_size=size, input_sha256=sha256, input_key=key,
               input_info=info, frames=info.get("frames"), created_at=utcnow(), callback_url=callback_url,
               webhook_state="pending" if callback_url else None)


def finish_idempotency(session: Session, owner: ApiKey, key: str, digest: str, status: int,
                       body: dict[str, Any], job_id: str) -> None:
    rec = session.scalar(select(IdempotencyRecord).where(IdempotencyRecord.owner_id == owner.id,
                                                         IdempotencyRecord.key == key))
    if rec is None:  # expired and cleared meanwhile: store afresh
        rec = IdempotencyRecord(owner_id=owner.id, key=key)
        session.add(rec)
    rec.state, rec.request_hash, rec.response_status = "done", digest, status
    rec.response_body, rec.job_id, rec.created_at = body, job_id, utcnow()

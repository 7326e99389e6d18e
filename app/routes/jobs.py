"""`/v1/jobs`: create (multipart upload), get, list, cancel."""

from __future__ import annotations

import logging
import uuid
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from app import admission, metrics
from app.auth import require_key
from app.deps import get_session, releases_connection
from app.repository import (active_count, get_owned, job_url, list_jobs, lock_owner, poll_job, request_cancel,
                            to_read)
from app.problems import Conflict, NotReady, Problem, Unprocessable
from app.schemas import SPEC, JobList, JobOptions, JobRead, ProblemRead
from app.settings import ApiSettings
from app.uploads import ReceivedUpload, receive_upload
from app.validation import validate_bundle, validate_video
from diffopt_core.body.canonical import BODY_NAME_PATTERN
from diffopt_core.jobspec import EXPORTS, FOOT_LOCK_MODES, HEIGHT_RANGE_M, MAX_FPS, PRESETS, PRIORS, RIGS, kind_of_head
from service.db.models import JOB_STATUSES, ApiKey, IdempotencyRecord, Job, utcnow
from service.db.session import get_engine
from service.queue import send_job
from service.storage import UploadStore

log = logging.getLogger("diffopt.api")
router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
Owner = Annotated[ApiKey, Depends(require_key)]
DB = Annotated[Session, Depends(get_session)]


def _problems(*codes: int) -> dict[int | str, dict]:
    return {c: {"model": ProblemRead, "content": {"application/problem+json": {}}} for c in codes}


UPLOAD_BODY = {
    "required": True,
    "content": {"multipart/form-data": {
        "schema": {
            "type": "object", "required": ["file"], "additionalProperties": False,
            "properties": {
                "file": {"type": "string", "format": "binary",
                         "description": "a video (MP4, MOV, AVI, MKV...) or a track bundle .npz (docs/bundle.md)"},
                "preset": {"type": "string", "enum": list(PRESETS), "default": SPEC.preset},
                "body_model": {"type": "string", "pattern": f"^{BODY_NAME_PATTERN}$", "default": SPEC.body_model,
                               "description": "one of the server's body models (the shipped anny-canonical-22 "
                                              "unless the operator installed more, e.g. SMPL)"},
                "fps": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_FPS,
                        "description": "override of the input frame rate"},
                "trim_start_s": {"type": "number", "minimum": 0},
                "trim_end_s": {"type": "number", "exclusiveMinimum": 0},
                "exports": {"type": "string", "description": f"comma-separated subset of {', '.join(EXPORTS)} "
                                                            "(fbx only where the server has Blender)",
                            "example": "npz,glb,bvh"},
                "foot_lock": {"type": "string", "enum": list(FOOT_LOCK_MODES), "default": SPEC.foot_lock,
                              "description": "foot contacts from the body odometer in the fit"},
                "prior": {"type": "string", "enum": list(PRIORS), "default": SPEC.prior,
                          "description": "motion prior, by its training data: bandai-cmu (non-commercial use) or "
                                         "cmu (permissive), where the server has it installed"},
                "rig": {"type": "string", "enum": list(RIGS), "default": SPEC.rig,
                        "description": "skeleton of the GLB, BVH and FBX: bone names, hierarchy, rest pose "
                                       "(docs/exports.md)"},
                "height_m": {"type": "number", "minimum": HEIGHT_RANGE_M[0], "maximum": HEIGHT_RANGE_M[1],
                             "description": "the subject's height in metres, if known (default: estimated)"},
                "callback_url": {"type": "string", "format": "uri", "maxLength": 2048,
                                 "description": "http(s) URL on a host of the server's webhook_allowed_hosts: "
                                                "POSTed a signed JSON body when the job ends (docs/service.md)"},
                "options": {"type": "string", "description": "the same options as one JSON object",
                            "example": '{"preset": "fast", "exports": ["npz", "glb"]}'},
            }},
        "encoding": {"file": {"contentType": "application/octet-stream"}},
        "examples": {"bundle": {"summary": "a track bundle, fast preset",
                                "value": {"file": "(binary .npz)", "preset": "fast", "exports": "npz,glb"}}},
    }},
}


@router.post(
    "", status_code=202, response_model=JobRead, summary="Submit a video or a track bundle",
    responses={202: {"description": "accepted and queued; `Location` names the job",
                     "headers": {"Location": {"schema": {"type": "string"}}}},
               **_problems(401, 409, 413, 415, 422, 429, 503)},
    openapi_extra={"requestBody": UPLOAD_BODY, "parameters": [{
        "name": "Idempotency-Key", "in": "header", "required": False, "schema": {"type": "string", "maxLength": 255},
        "description": "same key + same payload replays the first answer; other payload: 422; in flight: 409"}]},
)
async def create_job(request: Request, owner: Owner, session: DB) -> JSONResponse:
    settings, store = request.app.state.settings, request.app.state.store
    idem_key = request.headers.get("idempotency-key")
    record = None
    if idem_key is not None:
        record = await run_in_threadpool(_claim, session, owner, idem_key, settings)
    upload, stored = None, None
    try:
        if record is None:
            active = await run_in_threadpool(_active_count, session, owner)
            admission.check_quota(session, owner, settings, active)
        upload = await receive_upload(request, store.staging_dir, settings.max_upload_bytes)
        digest = admission.request_hash(upload.sha256, upload.fields)
        if record is not None:
            admission.check_replay(record, digest)
            upload.discard()
            headers = {"Location": job_url(record.job_id), "Idempotent-Replayed": "true"}
            return JSONResponse(record.response_body, status_code=record.response_status, headers=headers)
        options = admission.parse_options(upload.fields)
        callback_url = admission.parse_callback(upload.fields, settings)
        admission.check_body_model(options.body_model, settings)
        admission.check_prior(options.prior)
        admission.check_export_tools(options.exports, settings)
        admission.check_not_empty(upload.size, upload.path is not None)
        kind = kind_of_head(upload.head)
        if kind == "bundle":
            info = await run_in_threadpool(validate_bundle, upload.path, settings)
        else:
            info = await run_in_threadpool(validate_video, upload.path, upload.head, settings)
        job_id = uuid.uuid4().hex
        key = f"{job_id}.{'npz' if kind == 'bundle' else 'video'}"
        await run_in_threadpool(store.put, upload.path, key)
        upload.path, stored = None, key
        body = await run_in_threadpool(_insert, session, owner, settings, options, kind, upload, key, info,
                                       job_id, idem_key, digest, callback_url)
    except BaseException as exc:
        if upload is not None:
            upload.discard()
        if stored is not None:  # its row was not committed: no file may outlive the request
            await run_in_threadpool(store.delete, stored)
        if idem_key is not None and record is None and not isinstance(exc, Conflict):
            await run_in_threadpool(admission.release_idempotency, session, owner, idem_key)
        if isinstance(exc, Problem):
            metrics.JOBS_REJECTED.labels(reason=exc.extensions.get("reason", exc.slug)).inc()
        raise
    try:
        await run_in_threadpool(send_job, settings, job_id)
    except Exception as exc:
        log.exception("could not enqueue job %s", job_id)
        await run_in_threadpool(_fail_unsent, session, store, job_id, key, str(exc))
        raise NotReady(f"the job queue is unreachable ({exc.__class__.__name__}); the job was not queued") from None
    metrics.JOBS_CREATED.labels(kind=kind).inc()
    metrics.UPLOAD_BYTES.inc(upload.size)
    return JSONResponse(body, status_code=202, headers={"Location": job_url(job_id)})


def _claim(session: Session, owner: ApiKey, key: str, settings: ApiSettings) -> IdempotencyRecord | None:
    try:
        return admission.claim_idempotency(session, owner, key, settings)
    finally:
        session.close()


def _active_count(session: Session, owner: ApiKey) -> int:
    try:
        return active_count(session, owner)
    finally:
        session.close()  # no connection may be held while the upload streams in


def _insert(session: Session, owner: ApiKey, settings: ApiSettings, options: JobOptions, kind: str,
            upload: ReceivedUpload, key: str, info: dict, job_id: str, idem_key: str | None, digest: str,
            callback_url: str | None) -> dict:
    """The quota check and the insert in one transaction, under the key's row lock (atomic on both engines)."""
    try:
        lock_owner(session, owner)
        admission.check_quota(session, owner, settings, active_count(session, owner))
        job = admission.new_job(owner, options, kind, upload.filename, upload.size, upload.sha256, key, info,
                                job_id, callback_url)
        session.add(job)
        session.flush()
        body = to_read(session, job).model_dump(mode="json")
        if idem_key is not None:
            admission.finish_idempotency(session, owner, idem_key, digest, 202, body, job_id)
        session.commit()
    except BaseException:
        session.rollback()  # at once: the lock must not wait for the session's teardown
        raise
    return body


def _fail_unsent(session: Session, store: UploadStore, job_id: str, key: str, why: str) -> None:
    session.rollback()
    job = session.get(Job, job_id)
    if job is not None:
        job.status, job.error_code, job.finished_at = "failed", "queue_unreachable", utcnow()
        job.error_message = f"the job could not be sent to the queue: {why}"
        session.commit()
    store.delete(key)


@router.get("", response_model=JobList, summary="List your jobs, newest first", responses=_problems(401, 422))
@releases_connection
def get_jobs(owner: Owner, session: DB,
             status: Annotated[list[str] | None, Query(description="filter: one or more statuses")] = None,
             limit: Annotated[int, Query(ge=1, le=100)] = 20,
             cursor: Annotated[str | None, Query(max_length=512, description="`next_cursor` of the page before")]
             = None) -> JobList:
    statuses = [s for v in (status or []) for s in v.split(",") if s]
    bad = sorted(set(statuses) - set(JOB_STATUSES))
    if bad:
        raise Unprocessable(f"unknown status {', '.join(bad)}; use {', '.join(JOB_STATUSES)}")
    rows, nxt = list_jobs(session, owner, statuses, limit, cursor)
    return JobList(items=[to_read(session, j) for j in rows], next_cursor=nxt)


@router.get("/{job_id}", response_model=JobRead, summary="Status and progress of one job",
            responses=_problems(401, 404))
async def get_job(job_id: str, request: Request, owner: Owner) -> JSONResponse:
    """The hot path of every client: one thread hop and one query by (id, owner), no ORM session."""
    body = await run_in_threadpool(_poll, request.app.state.settings.resolved_database_url, owner.id, job_id)
    return JSONResponse(body)


def _poll(url: str, owner_id: int, job_id: str) -> dict:
    with get_engine(url).connect() as conn:
        return poll_job(conn, owner_id, job_id)


@router.post("/{job_id}/cancel", response_model=JobRead, status_code=202, summary="Cancel a job (idempotent)",
             responses=_problems(401, 404))
@releases_connection
def cancel_job(job_id: str, request: Request, owner: Owner, session: DB) -> JobRead:
    job = get_owned(session, owner, job_id)
    if request_cancel(session, job) and job.input_key and request.app.state.settings.upload_retention_s <= 0:
        request.app.state.store.delete(job.input_key)
    return to_read(session, job)

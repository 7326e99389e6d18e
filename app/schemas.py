"""Request and response bodies of the REST API (pydantic v2). Times are ISO 8601 UTC; progress is 0-100 %.

`JobOptions` is built from the core's job spec (`diffopt_core.jobspec`): names, limits and defaults live there.
"""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from diffopt_core.body.canonical import BODY_NAME_PATTERN
from diffopt_core.jobspec import (EXPORTS, FOOT_LOCK_MODES, HEIGHT_RANGE_M, INPUT_KINDS, MAX_FPS, PRESETS, PRIORS,
                                  RIGS, PipelineOptions)

SPEC = PipelineOptions()
"""The job spec's defaults."""
Preset = Literal[PRESETS]  # type: ignore[valid-type]  # a tuple subscript: one Literal of its items
Export = Literal[EXPORTS]  # type: ignore[valid-type]
FootLock = Literal[FOOT_LOCK_MODES]  # type: ignore[valid-type]
Prior = Literal[PRIORS]  # type: ignore[valid-type]
Rig = Literal[RIGS]  # type: ignore[valid-type]
InputKind = Literal[INPUT_KINDS]  # type: ignore[valid-type]
JobStatus = Literal["queued", "running", "succeeded", "failed", "canceled"]

JOB_EXAMPLE = {
    "id": "3f0c2a9b8d7e4f6a9b1c2d3e4f5a6b7c", "status": "running", "stage": "fit:guidance", "progress": 42.5,
    "eta_s": 81.3, "frames": 180, "queue_position": None, "attempts": 1,
    "options": {"body_model": SPEC.body_model, "preset": SPEC.preset, "fps": None, "trim_start_s": None,
                "trim_end_s": None, "exports": list(SPEC.exports), "foot_lock": SPEC.foot_lock,
                "prior": SPEC.prior, "rig": SPEC.rig, "height_m": None},
    "input": {"kind": "video", "name": "walk.mp4", "size": 1359598, "sha256": "9b" * 32,
              "info": {"frames": 178, "fps": 23.976, "width": 960, "height": 540, "rotation": 0}},
    "error": None, "created_at": "2026-12-16T17:00:00Z", "started_at": "2026-12-16T17:00:02Z",
    "finished_at": None, "links": {"self": "/v1/jobs/3f0c2a9b8d7e4f6a9b1c2d3e4f5a6b7c",
                                   "artifacts": "/v1/jobs/3f0c2a9b8d7e4f6a9b1c2d3e4f5a6b7c/artifacts"},
}


class JobOptions(BaseModel):
    """Fit options, sent as form fields or as one JSON form field `options`; unknown names are rejected."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"preset": "fast", "exports": ["npz", "glb"]},
        {"body_model": "anny-canonical-22", "fps": 30, "trim_start_s": 1.0, "trim_end_s": 6.5, "height_m": 1.78}]})

    body_model: str = Field(SPEC.body_model, pattern=f"^{BODY_NAME_PATTERN}$")
    """Body model of the output skeleton: one of the server's `body_models` (a 422 lists them)."""
    preset: Preset = SPEC.preset
    """Iteration preset of the fit."""
    fps: float | None = Field(None, gt=0, le=MAX_FPS)
    """Override of the input's frame rate (frames per second)."""
    trim_start_s: float | None = Field(None, ge=0)
    """Start of the part to process, seconds from the start."""
    trim_end_s: float | None = Field(None, gt=0)
    """End of the part to process, seconds from the start."""
    exports: list[Export] = Field(default_factory=lambda: list(SPEC.exports))
    """Artifacts to produce; `npz` (motion.npz) is always produced; `fbx` only where the server has Blender (a 422
    names it otherwise)."""
    foot_lock: FootLock = SPEC.foot_lock
    """Foot contacts from the body odometer in the fit (recorded in report.json)."""
    prior: Prior = SPEC.prior
    """Motion prior of the fit, by its training data: `bandai-cmu` (non-commercial use) or `cmu` (permissive), where
    the server has it installed (a 422 lists what is)."""
    rig: Rig = SPEC.rig
    """Skeleton of the GLB, BVH and FBX: bone names, hierarchy and rest pose (docs/exports.md; in report.json)."""
    height_m: float | None = Field(None, ge=HEIGHT_RANGE_M[0], le=HEIGHT_RANGE_M[1])
    """The subject's height in metres, if known: the body keeps the proportions estimated from the video (or the
    bundle's shape) at this height; null = estimated too (report.json's `subject`)."""

    @field_validator("exports", mode="before")
    @classmethod
    def _split(cls, v: object) -> object:
        if isinstance(v, str):
            return [p.strip() for p in v.split(",") if p.strip()]
        return v

    @model_validator(mode="after")
    def _check(self) -> JobOptions:
        if self.trim_start_s is not None and self.trim_end_s is not None and self.trim_end_s <= self.trim_start_s:
            raise ValueError(f"trim_end_s ({self.trim_end_s}) must be after trim_start_s ({self.trim_start_s})")
        self.exports = sorted(set(self.exports) | {"npz"}, key=EXPORTS.index)
        return self


class InputRead(BaseModel):
    kind: InputKind
    name: str
    size: int
    sha256: str
    info: dict


class JobError(BaseModel):
    code: str
    message: str


class WebhookDeliveryRead(BaseModel):
    """One delivery attempt: the receiver's HTTP status, or the error (timeout, refused connection...)."""

    attempt: int
    event: str
    at: dt.datetime
    status_code: int | None
    error: str | None
    duration_ms: float


class WebhookRead(BaseModel):
    """The job's webhook: `pending` until a delivery gets a 2xx (`delivered`) or the attempts run out (`failed`);
    `next_attempt_at` while one is due."""

    url: str
    state: Literal["pending", "delivered", "failed"]
    next_attempt_at: dt.datetime | None
    deliveries: list[WebhookDeliveryRead]


class JobRead(BaseModel):
    """One job. `queue_position` counts queued jobs ahead (0 = next), null unless queued."""

    model_config = ConfigDict(json_schema_extra={"examples": [JOB_EXAMPLE]})

    id: str
    status: JobStatus
    stage: str | None
    progress: float = Field(ge=0, le=100)
    eta_s: float | None = Field(None, ge=0, description="seconds left, estimated from the progress so far at the "
                                "average rate of this attempt; null unless running, and in its first 1 % / 2 s")
    frames: int | None
    queue_position: int | None
    attempts: int
    options: JobOptions
    input: InputRead
    error: JobError | None
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    webhook: WebhookRead | None = None
    links: dict[str, str]


class JobList(BaseModel):
    """A page of jobs, newest first; pass `next_cursor` as `cursor` for the next page (null: last page)."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"items": [JOB_EXAMPLE], "next_cursor": None}]})

    items: list[JobRead]
    next_cursor: str | None


class ArtifactRead(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "name": "motion.glb", "media_type": "model/gltf-binary", "size": 482133, "sha256": "5e" * 32,
        "etag": '"' + "5e" * 32 + '"', "url": "/v1/jobs/3f0c2a9b8d7e4f6a9b1c2d3e4f5a6b7c/artifacts/motion.glb"}]})

    name: str
    media_type: str
    size: int
    sha256: str
    etag: str
    url: str


class ArtifactList(BaseModel):
    items: list[ArtifactRead]


class ProblemRead(BaseModel):
    """RFC 9457 problem details."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "type": "https://diffopt.dev/problems/payload-too-large", "title": "Upload too large", "status": 413,
        "detail": "the upload exceeds the limit of 524288000 bytes", "limit": 524288000}]})

    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None

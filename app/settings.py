"""Service configuration, read only from the environment (and nothing else).

Every field can be set by an environment variable `DIFFOPT_<FIELD>`; the three deployment-wide ones also accept
their conventional names `DATABASE_URL`, `BROKER_URL` and `UPLOAD_DIR`. Sizes are bytes, durations seconds.
The defaults describe the embedded single-machine service: SQLite database, SQLite broker, local upload directory,
all under `data_dir`.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import AliasChoices, Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from diffopt_core.body.canonical import BODY_MODEL_NAME
from diffopt_core.jobspec import DEFAULT_THREADS, MAX_FPS, PRESETS

DEFAULT_DATA_DIR = Path.home() / ".local" / "share" / "diffopt"


class Settings(BaseSettings):
    """All service settings; build through `get_settings()` so tests can change the environment first."""

    model_config = SettingsConfigDict(env_prefix="DIFFOPT_", extra="ignore", frozen=True)

    environment: Literal["local", "production"] = "local"
    """`production` refuses SQLite and the SQLite broker (they are for one machine only)."""
    data_dir: Path = DEFAULT_DATA_DIR
    """Where the embedded defaults keep the database, the broker and uploads."""
    database_url: str | None = Field(None, validation_alias=AliasChoices("DATABASE_URL", "DIFFOPT_DATABASE_URL"))
    """SQLAlchemy URL of the database holding jobs and artifacts; default: SQLite in `data_dir`."""
    broker_url: str | None = Field(None, validation_alias=AliasChoices("BROKER_URL", "DIFFOPT_BROKER_URL"))
    """Celery broker URL; default: kombu's SQLAlchemy transport on a SQLite file in `data_dir`."""
    task_queue: str = "diffopt"
    """Name of the Celery queue the API sends jobs to and the workers consume."""
    upload_backend: Literal["local", "s3"] = "local"
    """Where uploaded inputs wait for their worker: a (shared) directory or an S3-compatible bucket."""
    upload_dir: Path | None = Field(None, validation_alias=AliasChoices("UPLOAD_DIR", "DIFFOPT_UPLOAD_DIR"))
    """Directory of the local upload store; default `data_dir/uploads`."""
    s3_bucket: str | None = None
    """Bucket of the S3 upload store."""
    s3_endpoint_url: str | None = None
    """Endpoint of an S3-compatible server (MinIO, Ceph); None = AWS."""
    s3_prefix: str = "uploads/"
    """Key prefix of uploads in the bucket."""
    upload_retention_s: float = 0.0
    """How long an input is kept after its job ended (0 = removed at once)."""
    body_models: tuple[str, ...] = (BODY_MODEL_NAME,)
    """Body models jobs may ask for: the shipped one plus names installed on every worker in $DIFFOPT_BODY_DIR
    (`diffopt body import-smpl`), e.g. DIFFOPT_BODY_MODELS='["anny-canonical-22", "smpl-neutral"]'."""
    max_upload_bytes: int = 500 * 1024 * 1024
    """Largest accepted upload; larger ones are cut off while streaming with 413."""
    upload_chunk_bytes: int = 1024 * 1024
    """Chunk size used when streaming uploads to the store."""
    max_video_duration_s: float = 600.0
    """Longest accepted video."""
    max_video_pixels: int = 3840 * 2160
    """Largest accepted frame (width x height, after rotation)."""
    max_video_side: int = 4096
    """Largest accepted frame side in pixels."""
    min_video_fps: float = 5.0
    """Lowest accepted frame rate."""
    max_video_fps: float = MAX_FPS
    """Highest accepted frame rate."""
    min_video_frames: int = 2
    """Fewest frames a video must have."""
    max_active_jobs_per_key: int = 4
    """Queued + running jobs one API key may have; past it POST /v1/jobs answers 429."""
    retry_after_s: int = 30
    """Value of `Retry-After` on 429 answers."""
    max_attempts: int = 3
    """Times a job may be started (a worker that dies mid-job costs one) before it is failed."""
    soft_time_limit_s: float = 3 * 3600.0
    """Soft time limit of one job; the task stops cleanly and the job fails."""
    hard_time_limit_s: float = 3 * 3600.0 + 300.0
    """Hard time limit; the worker process running the job is killed."""
    heartbeat_interval_s: float = 2.0
    """How often a running job writes its progress and heartbeat to its row."""
    heartbeat_timeout_s: float = 120.0
    """A running job whose heartbeat is older than this is considered lost by the reaper."""
    reaper_interval_s: float = 30.0
    """How often each worker looks for lost jobs and expired uploads."""
    torch_threads: int = DEFAULT_THREADS
    """Torch intra-op threads per job (the worker's CPU share)."""
    worker_max_tasks_per_child: int = 20
    """Jobs a worker child runs before it is replaced (bounds memory growth)."""
    worker_max_memory_per_child_kb: int = 8 * 1024 * 1024
    """Resident memory after which a worker child is replaced."""
    pipeline: str = "diffopt_core.pipeline:run_pipeline"
    """`module:function` the worker runs for a job."""
    fit_overrides: str = ""
    """JSON {preset: FitConfig overrides}, e.g. {"fast": {"iters": {"warmup": 100}}}; empty = presets as shipped."""
    idempotency_ttl_s: float = 24 * 3600.0
    """How long an Idempotency-Key answer is replayed."""
    idempotency_in_flight_s: float = 3600.0
    """An in-flight Idempotency-Key record older than this is considered abandoned."""

    @model_validator(mode="after")
    def _check_limits(self) -> Settings:
        if self.soft_time_limit_s >= self.hard_time_limit_s:
            raise ValueError("soft_time_limit_s must be below hard_time_limit_s")
        if self.environment == "production":
            for name, url in (("DATABASE_URL", self.database_url), ("BROKER_URL", self.broker_url)):
                if not url or "sqlite" in url:
                    raise ValueError(f"{name} must name a server database/broker in production, got {url!r}")
        if self.fit_overrides:
            try:
                table = json.loads(self.fit_overrides)
                if not isinstance(table, dict) or not all(isinstance(v, dict) for v in table.values()):
                    raise ValueError
            except ValueError:
                raise ValueError(f"fit_overrides must be a JSON object of objects, got {self.fit_overrides!r}") from None
            unknown = sorted(set(table) - set(PRESETS))
            if unknown:
                raise ValueError(f"fit_overrides has unknown preset(s) {unknown}; use {', '.join(PRESETS)}")
        if self.upload_backend == "s3" and not self.s3_bucket:
            raise ValueError("upload_backend=s3 needs DIFFOPT_S3_BUCKET")
        return self

    def fit_overrides_for(self, preset: str) -> dict:
        return dict(json.loads(self.fit_overrides).get(preset, {})) if self.fit_overrides else {}

    @property
    def resolved_database_url(self) -> str:
        return self.database_url or f"sqlite:///{self.data_dir / 'diffopt.sqlite3'}"

    @property
    def resolved_broker_url(self) -> str:
        return self.broker_url or f"sqla+sqlite:///{self.data_dir / 'broker.sqlite3'}"

    @property
    def resolved_upload_dir(self) -> Path:
        return self.upload_dir or self.data_dir / "uploads"

    @property
    def visibility_timeout_s(self) -> int:
        """Redis redelivers an unacked message after this; above the hard limit so no job runs twice."""
        return int(self.hard_time_limit_s + 600)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings, read from the environment on first use."""
    return Settings()

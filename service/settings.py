"""Settings the API and the worker share, read only from the environment (and nothing else).

`app.settings.ApiSettings` adds the HTTP admission limits, `worker.settings.WorkerSettings` what only a worker
needs; both extend `ServiceSettings`, so one environment configures a whole deployment. Every field can be set
by an environment variable `DIFFOPT_<FIELD>`; the three deployment-wide ones also accept their conventional names
`DATABASE_URL`, `BROKER_URL` and `UPLOAD_DIR`. Sizes are bytes, durations seconds. The defaults describe the
embedded single-machine service: SQLite database, SQLite broker, local upload directory, all under `data_dir`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import AliasChoices, Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from diffopt_core.body.canonical import BODY_MODEL_NAME

DEFAULT_DATA_DIR = Path.home() / ".local" / "share" / "diffopt"


class ServiceSettings(BaseSettings):
    """What the API and the worker must agree on: where the database, the queue and the uploads are, the job
    time limits (the queue's visibility timeout follows them) and the retention times."""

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
    orphan_upload_grace_s: float = 3600.0
    """An upload file with no job row (its request failed after storing it) is removed by the reaper once older
    than this; younger ones may belong to a request still committing its row."""
    body_models: tuple[str, ...] = (BODY_MODEL_NAME,)
    """Body models jobs may ask for: the shipped one plus names installed on every worker in its `body_dir`
    (`diffopt body import-smpl`), e.g. DIFFOPT_BODY_MODELS='["anny-canonical-22", "smpl-neutral"]'."""
    soft_time_limit_s: float = 3 * 3600.0
    """Soft time limit of one job; the task stops cleanly and the job fails."""
    hard_time_limit_s: float = 3 * 3600.0 + 300.0
    """Hard time limit; the worker process running the job is killed."""
    idempotency_ttl_s: float = 24 * 3600.0
    """How long an Idempotency-Key answer is replayed."""
    webhook_allowed_hosts: tuple[str, ...] = ()
    """Hosts a job's `callback_url` may name: `hooks.lab-a.org` (that host), `*.lab-a.org` (its subdomains) or
    `127.0.0.1:9000` (that host and port); empty = no webhooks (a callback_url is refused). No other host is ever
    called (no open SSRF)."""
    webhook_secret: str | None = None
    """HMAC-SHA256 key of the `X-DiffOpt-Signature` header; needed (32 characters or more) once hosts are allowed."""
    webhook_max_attempts: int = Field(6, ge=1, le=20)
    """Deliveries tried per job before its webhook is marked failed."""
    webhook_backoff_s: float = Field(10.0, gt=0)
    """Wait after the first failed delivery; it doubles after each further one."""
    webhook_backoff_max_s: float = Field(3600.0, gt=0)
    """The longest wait between two deliveries."""
    webhook_timeout_s: float = Field(10.0, gt=0)
    """Time the receiver has to answer one delivery."""

    @model_validator(mode="after")
    def _check_service(self) -> ServiceSettings:
        if self.soft_time_limit_s >= self.hard_time_limit_s:
            raise ValueError("soft_time_limit_s must be below hard_time_limit_s")
        if self.environment == "production":
            for name, url in (("DATABASE_URL", self.database_url), ("BROKER_URL", self.broker_url)):
                if not url or "sqlite" in url:
                    raise ValueError(f"{name} must name a server database/broker in production, got {url!r}")
        if self.webhook_allowed_hosts and len(self.webhook_secret or "") < 32:
            raise ValueError("webhook_allowed_hosts needs DIFFOPT_WEBHOOK_SECRET of 32 characters or more (the "
                             "receivers check the HMAC signature with it)")
        if self.upload_backend == "s3" and not self.s3_bucket:
            raise ValueError("upload_backend=s3 needs DIFFOPT_S3_BUCKET")
        return self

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


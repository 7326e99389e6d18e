"""The worker's settings: the shared service settings plus what only a worker reads (attempts, heartbeats, the
reaper, threads, child recycling, the pipeline callable and the operator's fit overrides).

Read from the environment like every setting (`DIFFOPT_<FIELD>`); durations are seconds.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from pydantic import model_validator

from diffopt_core.jobspec import DEFAULT_THREADS, PRESETS
from service.settings import ServiceSettings


class WorkerSettings(ServiceSettings):
    """Settings of a worker process; build through `get_settings()` so tests can change the environment first."""

    max_attempts: int = 3
    """Times a job may be started (a worker that dies mid-job costs one) before it is failed."""
    heartbeat_interval_s: float = 2.0
    """How often a running job writes its progress and heartbeat to its row."""
    heartbeat_timeout_s: float = 120.0
    """A running job whose heartbeat is older than this is considered lost by the reaper."""
    reaper_interval_s: float = 30.0
    """How often each worker looks for lost jobs and expired uploads."""
    webhook_poll_s: float = 2.0
    """How often each worker looks for webhooks due (of ended jobs, or retries whose back-off has passed)."""
    torch_threads: int = DEFAULT_THREADS
    """Torch intra-op threads per job (the worker's CPU share)."""
    worker_max_tasks_per_child: int = 20
    """Jobs a worker child runs before it is replaced (bounds memory growth)."""
    worker_max_memory_per_child_kb: int = 8 * 1024 * 1024
    """Resident memory after which a worker child is replaced."""
    body_dir: Path | None = None
    """Folder of the body assets installed on this worker (`diffopt body import-smpl`); default ~/.diffopt/bodies."""
    pipeline: str = "diffopt_core.pipeline:run_pipeline"
    """`module:function` the worker runs for a job."""
    fit_overrides: str = ""
    """JSON {preset: FitConfig overrides}, e.g. {"fast": {"iters": {"warmup": 100}}}; empty = presets as shipped."""

    @model_validator(mode="after")
    def _check_worker(self) -> WorkerSettings:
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
        return self

    def fit_overrides_for(self, preset: str) -> dict:
        """The operator's FitConfig overrides for `preset` (empty: the preset as shipped)."""
        return dict(json.loads(self.fit_overrides).get(preset, {})) if self.fit_overrides else {}


@lru_cache(maxsize=1)
def get_settings() -> WorkerSettings:
    """The worker process's settings, read from the environment on first use."""
    return WorkerSettings()

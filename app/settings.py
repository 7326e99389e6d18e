"""The API's settings: the shared service settings plus the HTTP admission limits (uploads, videos, quotas).

Read from the environment like every setting (`DIFFOPT_<FIELD>`); sizes are bytes, durations seconds.
"""

from __future__ import annotations

import shutil
from functools import lru_cache

from pydantic import Field

from diffopt_core.jobspec import MAX_FPS
from service.settings import ServiceSettings


class ApiSettings(ServiceSettings):
    """Settings of an API process; build through `get_settings()` so tests can change the environment first."""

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
    max_video_fps: float = Field(MAX_FPS, gt=0, le=MAX_FPS)
    """Highest accepted frame rate (at most the job spec's cap, which the decoder and the bundle check enforce)."""
    min_video_frames: int = 2
    """Fewest frames a video must have."""
    max_bundle_frames: int = Field(18_000, gt=1, le=100_000)
    """Most frames in an uploaded track bundle (600 s at 30 fps); the .npz's inflated-size caps derive from it,
    so one upload's validation stays within about 100 MB (at most the core's MAX_FRAMES)."""
    max_active_jobs_per_key: int = 4
    """Queued + running jobs one API key may have; past it POST /v1/jobs answers 429."""
    retry_after_s: int = 30
    """Value of `Retry-After` on 429 answers."""
    key_cache_ttl_s: float = Field(5.0, ge=0, le=300)
    """How long an API process trusts a key it has looked up; a revoked key is refused within this (0: no cache)."""
    idempotency_in_flight_s: float = 3600.0
    """An in-flight Idempotency-Key record older than this is considered abandoned."""
    export_tools: tuple[str, ...] | None = None
    """External programs the workers have for the exports that need one (`jobspec.EXPORT_TOOLS`: `blender` for
    fbx), e.g. DIFFOPT_EXPORT_TOOLS='["blender"]'; None (default): those on this process's PATH, right where the
    API and the workers share an image (docker-compose.yml)."""

    def has_export_tool(self, tool: str) -> bool:
        """Whether the workers can run `tool` (`export_tools`, else this process's PATH)."""
        return tool in self.export_tools if self.export_tools is not None else shutil.which(tool) is not None


@lru_cache(maxsize=1)
def get_settings() -> ApiSettings:
    """The API process's settings, read from the environment on first use."""
    return ApiSettings()

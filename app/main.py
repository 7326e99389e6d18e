"""The FastAPI application factory: `uvicorn app.main:create_app --factory`.

Refuses to start on a database that is not at the latest Alembic revision (it never creates tables itself).
"""

from __future__ import annotations

import gc
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from app import metrics
from app.auth import KeyCache
from app.nul_guard import NulGuardMiddleware
from app.problems import install_handlers
from app.request_id import RequestIdMiddleware
from app.routes import artifacts, health, jobs
from app.settings import ApiSettings, get_settings
from diffopt_core import __version__
from service.db.session import check_migrated
from service.storage import make_upload_store

log = logging.getLogger("diffopt.api")

DESCRIPTION = """Upload a video of a person filmed by a moving camera (or a track bundle), poll the job, download
its 3D world motion (motion.npz, GLB, BVH, report, previews). Authenticate with `X-API-Key`; errors are RFC 9457
problem+json."""


def create_app(settings: ApiSettings | None = None) -> FastAPI:
    settings = settings or get_settings()
    check_migrated(settings.resolved_database_url)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # The ~140k objects of the imports (FastAPI, SQLAlchemy, NumPy, OpenCV...) live as long as the process:
        # moved out of the collector's reach, a full collection stops costing 100+ ms (a stall of every poll).
        gc.collect()
        gc.freeze()
        yield

    app = FastAPI(title="DiffOpt job service", version=__version__, description=DESCRIPTION, lifespan=lifespan,
                  openapi_tags=[{"name": "jobs"}, {"name": "artifacts"}, {"name": "health"}])
    app.state.settings = settings
    app.state.store = make_upload_store(settings)
    app.state.key_cache = KeyCache(settings.key_cache_ttl_s)
    install_handlers(app)
    app.add_middleware(NulGuardMiddleware)  # innermost of the three: metrics count its 400s
    app.add_middleware(metrics.MetricsMiddleware)
    app.add_middleware(RequestIdMiddleware)
    metrics.register_job_collector(settings.resolved_database_url)
    app.include_router(jobs.router)
    app.include_router(artifacts.router)
    app.include_router(health.router)
    _mount_viewer(app)
    return app


def _mount_viewer(app: FastAPI) -> None:
    """The exports engineer's viewer (app/viewer/routes.py), when it is installed."""
    try:
        from app.viewer.routes import router as viewer_router
    except ModuleNotFoundError as exc:
        if exc.name in ("app.viewer", "app.viewer.routes"):
            return
        raise
    app.include_router(viewer_router)

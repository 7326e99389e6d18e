"""`/healthz` (the process answers), `/readyz` (database migrated and broker reachable), `/metrics`."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from sqlalchemy import text

from app.metrics import REGISTRY
from app.problems import NotReady, problem_response
from service.db.session import check_migrated, get_engine
from service.queue import ping_broker

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="Liveness")
async def healthz() -> dict[str, str]:
    return {"status": "ok"}


def _check(settings) -> dict[str, str]:  # noqa: ANN001
    checks: dict[str, str] = {}
    try:
        with get_engine(settings.resolved_database_url).connect() as conn:
            conn.execute(text("SELECT 1"))
        check_migrated(settings.resolved_database_url)
        checks["database"] = "ok"
    except Exception as exc:
        checks["database"] = f"{exc.__class__.__name__}: {exc}"[:300]
    try:
        ping_broker(settings)
        checks["broker"] = "ok"
    except Exception as exc:
        checks["broker"] = f"{exc.__class__.__name__}: {exc}"[:300]
    return checks


@router.get("/readyz", summary="Readiness: database and broker reachable",
            responses={503: {"description": "not ready", "content": {"application/problem+json": {}}}})
async def readyz(request: Request) -> JSONResponse:
    checks = await run_in_threadpool(_check, request.app.state.settings)
    if all(v == "ok" for v in checks.values()):
        return JSONResponse({"status": "ready", "checks": checks})
    failing = ", ".join(f"{k}: {v}" for k, v in checks.items() if v != "ok")
    return problem_response(NotReady(f"not ready: {failing}", checks=checks), "/readyz")


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {CONTENT_TYPE_LATEST: {}}}})
def metrics() -> Response:
    return Response(generate_latest(REGISTRY), media_type=CONTENT_TYPE_LATEST)

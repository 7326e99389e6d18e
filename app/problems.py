"""RFC 9457 problem details: error classes that carry their HTTP status, and the handlers that render them.

Every error answer of the API is `application/problem+json` with `type`, `title`, `status`, `detail` and, where
useful, extension members (`errors`, `limit`, ...).
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from app.metrics import CLIENT_CLOSED_REQUEST
from app.request_id import HEADER as REQUEST_ID_HEADER
from app.request_id import request_id_of

log = logging.getLogger("diffopt.api")

PROBLEM_MEDIA_TYPE = "application/problem+json"
TYPE_BASE = "https://diffopt.dev/problems/"


class Problem(Exception):
    """An error answer. Subclasses fix `status`, `slug` and `title`; `detail` says what exactly went wrong."""

    status = 400
    slug = "bad-request"
    title = "Bad request"

    def __init__(self, detail: str, headers: dict[str, str] | None = None, **extensions: Any) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = headers or {}
        self.extensions = extensions

    def body(self, instance: str | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {"type": TYPE_BASE + self.slug, "title": self.title, "status": self.status,
                               "detail": self.detail}
        if instance:
            out["instance"] = instance
        out.update(self.extensions)
        return out


class Unauthorized(Problem):
    status, slug, title = 401, "unauthorized", "Missing or invalid API key"


class NotFound(Problem):
    status, slug, title = 404, "not-found", "Not found"


class Conflict(Problem):
    status, slug, title = 409, "conflict", "Conflict"


class PayloadTooLarge(Problem):
    status, slug, title = 413, "payload-too-large", "Upload too large"


class UnsupportedMedia(Problem):
    status, slug, title = 415, "unsupported-media-type", "Unsupported input"


class RangeNotSatisfiable(Problem):
    status, slug, title = 416, "range-not-satisfiable", "Range not satisfiable"


class Unprocessable(Problem):
    status, slug, title = 422, "unprocessable-content", "Invalid request content"


class InvalidInput(Problem):
    status, slug, title = 422, "invalid-input", "Input rejected"


class IdempotencyMismatch(Problem):
    status, slug, title = 422, "idempotency-key-reused", "Idempotency-Key reused with another payload"


class TooManyJobs(Problem):
    status, slug, title = 429, "too-many-jobs", "Concurrency limit reached"


class NotReady(Problem):
    status, slug, title = 503, "not-ready", "Service not ready"


def problem_response(problem: Problem, instance: str | None = None) -> JSONResponse:
    return JSONResponse(problem.body(instance), status_code=problem.status, headers=problem.headers,
                        media_type=PROBLEM_MEDIA_TYPE)


_HTTP_TITLES = {404: NotFound, 405: Problem, 401: Unauthorized}


def install_handlers(app: FastAPI) -> None:
    """Render Problem, framework HTTP errors, validation errors and unexpected errors as problem+json."""

    @app.exception_handler(Problem)
    async def _problem(request: Request, exc: Problem) -> JSONResponse:
        return problem_response(exc, request.url.path)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        cls = _HTTP_TITLES.get(exc.status_code, Problem)
        problem = cls(str(exc.detail), headers=dict(exc.headers or {}))
        problem.status = exc.status_code
        if exc.status_code == 405:
            problem.slug, problem.title = "method-not-allowed", "Method not allowed"
        return problem_response(problem, request.url.path)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"loc": [str(p) for p in e.get("loc", ())], "msg": e.get("msg", "")} for e in exc.errors()]
        detail = "; ".join(f"{'.'.join(e['loc'])}: {e['msg']}" for e in errors)
        return problem_response(Unprocessable(detail, errors=errors), request.url.path)

    @app.exception_handler(ClientDisconnect)
    async def _gone(request: Request, exc: ClientDisconnect) -> Response:
        """Nobody reads this answer; 499 (nginx's "client closed request") keeps it out of the 500s."""
        return Response(status_code=CLIENT_CLOSED_REQUEST)

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        rid = request_id_of(request)
        log.error("internal error on %s %s, request_id=%s", request.method, request.url.path, rid, exc_info=exc)
        problem = Problem(f"internal error; quote request id {rid} (it is in the server log)", request_id=rid,
                          headers={REQUEST_ID_HEADER: rid})
        problem.status, problem.slug, problem.title = 500, "internal-error", "Internal server error"
        return problem_response(problem, request.url.path)

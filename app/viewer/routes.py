"""The browser viewer: static pages that play a job's GLB with three.js and list a key's jobs.

Routes (mount with `app.include_router(router)`):
- `GET /v1/jobs/{job_id}/view`: the job page (status while it runs, then the animated figure, the root trajectory
  and the camera path, with play/pause and a time slider).
- `GET /v1/view`: the jobs of a key, newest first, with progress, each linking to its page.
- `GET /v1/viewer/static/{path}`: the pages' own JS/CSS and three.js 0.187.0 (MIT), vendored in `static/vendor/`
  with its LICENSE and shipped in the Python package (re-vendored by `app/viewer/vendor.mjs`; no CDN, no npm).

The pages hold no data and need no key to load: their scripts call the JSON API (`/v1/jobs...`) with the
`X-API-Key` header. The key comes from `#key=...` (preferred: a fragment never reaches the server or its logs),
from `?key=...` (removed from the address bar at once), or from a form on the page; it is kept in the tab's
sessionStorage only. No torch import here.
"""

from __future__ import annotations

import mimetypes
import re
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse

STATIC_DIR = Path(__file__).resolve().with_name("static")
VENDOR_DIR = STATIC_DIR / "vendor"
_JOB_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_MEDIA = {".js": "text/javascript", ".mjs": "text/javascript", ".css": "text/css", ".html": "text/html"}

router = APIRouter(tags=["viewer"])


@lru_cache(maxsize=4)
def _template(name: str) -> str:
    return (STATIC_DIR / name).read_text(encoding="utf-8")


def _page(request: Request, name: str, job_id: str = "") -> HTMLResponse:
    base = request.scope.get("root_path", "").rstrip("/")
    html = _template(name).replace("{{BASE}}", base).replace("{{JOB_ID}}", job_id)
    headers = {"Cache-Control": "no-store", "Referrer-Policy": "no-referrer",
               "Content-Security-Policy": "default-src 'self'; script-src 'self' 'unsafe-inline'; "
                                          "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; media-src 'self' blob:; "
                                          "connect-src 'self' blob: data:; object-src 'none'; base-uri 'none'"}
    return HTMLResponse(html, headers=headers)


@router.get("/v1/jobs/{job_id}/view", response_class=HTMLResponse, summary="Viewer page of one job",
            description="HTML page that shows the job's status while it runs and then plays its GLB (three.js). "
                        "The page asks for the API key (or reads `#key=` / `?key=`) and calls the JSON API.")
def job_view(job_id: str, request: Request) -> HTMLResponse:
    if not _JOB_ID.match(job_id):
        raise HTTPException(status_code=404, detail="no such job")
    return _page(request, "job.html", job_id)


@router.get("/v1/view", response_class=HTMLResponse, summary="Viewer page listing a key's jobs",
            description="HTML page that lists the caller's jobs with status and progress, linking to each viewer.")
def jobs_view(request: Request) -> HTMLResponse:
    return _page(request, "jobs.html")


@router.get("/v1/viewer/static/{path:path}", include_in_schema=False)
def viewer_static(path: str) -> FileResponse:
    target = _resolve_static(path)
    media = _MEDIA.get(target.suffix) or mimetypes.guess_type(target.name)[0] or "application/octet-stream"
    return FileResponse(target, media_type=media, headers={"Cache-Control": "public, max-age=3600"})


def _resolve_static(path: str) -> Path:
    """The file for a static URL path, refusing anything outside the static folder."""
    parts = path.split("/")
    if not path or any(p in ("", ".", "..") or p.startswith(".") or "\\" in p for p in parts):
        raise HTTPException(status_code=404, detail="not found")
    candidate = (STATIC_DIR / path).resolve()
    if candidate.is_file() and STATIC_DIR in candidate.parents:
        return candidate
    raise HTTPException(status_code=404, detail="not found")

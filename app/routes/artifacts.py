"""`/v1/jobs/{id}/artifacts`: list and download, with a strong ETag (SHA-256 of the content) and byte ranges.

Artifact bytes live in the database; a download reads only the requested range (SQL `substr`), so a partial
request does not load the whole blob. Names are checked against a strict pattern: no paths, no traversal.
"""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.auth import require_key
from app.deps import get_session, releases_connection
from app.repository import artifact_read, get_owned
from app.problems import NotFound, RangeNotSatisfiable, Unprocessable
from app.routes.jobs import _problems
from app.schemas import ArtifactList
from service.db.models import ApiKey, Artifact, ArtifactBlob

router = APIRouter(prefix="/v1/jobs/{job_id}/artifacts", tags=["artifacts"])
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
RANGE_RE = re.compile(r"^bytes=(\d*)-(\d*)$")
Owner = Annotated[ApiKey, Depends(require_key)]
DB = Annotated[Session, Depends(get_session)]


def check_name(name: str) -> str:
    if not NAME_RE.fullmatch(name) or ".." in name:
        raise Unprocessable(f"invalid artifact name {name[:80]!r}: names are plain file names such as motion.npz "
                            "(letters, digits, '_', '-', '.'; no paths)")
    return name


def parse_range(header: str, size: int) -> tuple[int, int] | None:
    """(start, end inclusive) of a single `bytes=` range, None for a header we ignore (multi-range)."""
    m = RANGE_RE.fullmatch(header.strip())
    if m is None:
        return None
    first, last = m.groups()
    if first == "" and last == "":
        return None
    if first == "":
        length = int(last)
        if length == 0:
            raise RangeNotSatisfiable(f"empty suffix range; the artifact has {size} bytes",
                                      headers={"Content-Range": f"bytes */{size}"})
        return max(0, size - length), size - 1
    start = int(first)
    end = min(int(last), size - 1) if last else size - 1
    if start >= size or (last and int(last) < start):
        raise RangeNotSatisfiable(f"range {header!r} is outside the artifact's {size} bytes",
                                  headers={"Content-Range": f"bytes */{size}"})
    return start, end


@router.get("", response_model=ArtifactList, summary="Artifacts of a job", responses=_problems(401, 404))
@releases_connection
def list_artifacts(job_id: str, owner: Owner, session: DB) -> ArtifactList:
    job = get_owned(session, owner, job_id)
    return ArtifactList(items=[artifact_read(job.id, a) for a in job.artifacts])


@router.get(
    "/{name}", summary="Download an artifact (ETag, Range)", response_class=Response,
    responses={200: {"content": {"application/octet-stream": {}}, "description": "the artifact's bytes"},
               206: {"description": "the requested byte range"}, 304: {"description": "not modified"},
               **_problems(401, 404, 416, 422)},
)
@releases_connection
def download_artifact(job_id: str, name: str, request: Request, owner: Owner, session: DB) -> Response:
    job = get_owned(session, owner, job_id)
    check_name(name)
    art = session.scalar(select(Artifact).where(Artifact.job_id == job.id, Artifact.name == name))
    if art is None:
        raise NotFound(f"job {job.id} has no artifact {name!r}")
    etag = f'"{art.sha256}"'
    headers = {"ETag": etag, "Accept-Ranges": "bytes", "Cache-Control": "private, max-age=31536000, immutable",
               "Content-Disposition": f'attachment; filename="{art.name}"'}
    inm = request.headers.get("if-none-match")
    if inm and (inm.strip() == "*" or etag in [t.strip() for t in inm.split(",")]):
        return Response(status_code=304, headers=headers)
    rng = request.headers.get("range")
    if_range = request.headers.get("if-range")
    span = parse_range(rng, art.size) if rng and (if_range is None or if_range.strip() == etag) else None
    if span is None:
        data = session.scalar(select(ArtifactBlob.data).where(ArtifactBlob.key == art.storage_key))
        return Response(bytes(data), media_type=art.media_type, headers=headers)
    start, end = span
    data = session.scalar(select(func.substr(ArtifactBlob.data, start + 1, end - start + 1))
                          .where(ArtifactBlob.key == art.storage_key))
    headers["Content-Range"] = f"bytes {start}-{end}/{art.size}"
    return Response(bytes(data), status_code=206, media_type=art.media_type, headers=headers)

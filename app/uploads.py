"""Streaming multipart reception: the `file` part goes to a staging file in chunks, never whole into memory.

The byte cap is enforced while streaming (413 as soon as it is passed); the staging file is deleted on any
failure, so a rejected upload leaves nothing behind. Other parts are small text fields (options).
"""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import python_multipart
from python_multipart.multipart import parse_options_header
from starlette.requests import ClientDisconnect, Request

from app.problems import PayloadTooLarge, Unprocessable

MAX_FIELD_BYTES = 64 * 1024
MAX_FIELDS = 32
FIELD_OVERHEAD_BYTES = 1024 * 1024


@dataclass
class ReceivedUpload:
    """The parsed request: text fields, and the staged `file` part with its size, SHA-256 and first bytes."""

    fields: dict[str, list[str]] = field(default_factory=dict)
    path: Path | None = None
    filename: str = ""
    size: int = 0
    sha256: str = ""
    head: bytes = b""

    def discard(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)
            self.path = None


class _Parser:
    def __init__(self, staging_dir: Path, max_bytes: int) -> None:
        self.staging_dir, self.max_bytes = staging_dir, max_bytes
        self.out = ReceivedUpload()
        self._hasher = hashlib.sha256()
        self._fh = None
        self._name: str | None = None
        self._is_file = False
        self._data = bytearray()
        self._hname, self._hvalue, self._disposition = b"", b"", b""

    def on_part_begin(self) -> None:
        self._name, self._is_file, self._data, self._disposition = None, False, bytearray(), b""

    def on_header_field(self, data: bytes, start: int, end: int) -> None:
        self._hname += data[start:end]

    def on_header_value(self, data: bytes, start: int, end: int) -> None:
        self._hvalue += data[start:end]

    def on_header_end(self) -> None:
        if self._hname.lower() == b"content-disposition":
            self._disposition = self._hvalue
        self._hname, self._hvalue = b"", b""

    def on_headers_finished(self) -> None:
        _, opts = parse_options_header(self._disposition)
        if b"name" not in opts:
            raise Unprocessable("a multipart part has no name in its Content-Disposition")
        self._name = opts[b"name"].decode("utf-8", "replace")
        if self._name == "file":
            if self.out.path is not None:
                raise Unprocessable("send exactly one `file` part")
            self._is_file = True
            name = opts.get(b"filename", b"upload").decode("utf-8", "replace").replace("\x00", "")
            self.out.filename = name[-255:] or "upload"  # stored in the job row: no NUL (PostgreSQL refuses it)
            self.out.path = self.staging_dir / f"{uuid.uuid4().hex}.part"
            self._fh = self.out.path.open("wb")
        elif sum(len(v) for v in self.out.fields.values()) >= MAX_FIELDS:
            raise Unprocessable(f"too many form fields (limit {MAX_FIELDS})")

    def on_part_data(self, data: bytes, start: int, end: int) -> None:
        chunk = data[start:end]
        if self._is_file:
            self.out.size += len(chunk)
            if self.out.size > self.max_bytes:
                raise PayloadTooLarge(f"the upload exceeds the limit of {self.max_bytes} bytes",
                                      limit=self.max_bytes)
            if len(self.out.head) < 64:
                self.out.head += chunk[: 64 - len(self.out.head)]
            self._hasher.update(chunk)
            self._fh.write(chunk)
        else:
            self._data += chunk
            if len(self._data) > MAX_FIELD_BYTES:
                raise Unprocessable(f"form field {self._name!r} exceeds {MAX_FIELD_BYTES} bytes")

    def on_part_end(self) -> None:
        if self._is_file:
            self._fh.close()
            self._fh = None
            self.out.sha256 = self._hasher.hexdigest()
        elif self._name is not None:
            self.out.fields.setdefault(self._name, []).append(self._data.decode("utf-8", "replace"))

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


async def receive_upload(request: Request, staging_dir: Path, max_bytes: int) -> ReceivedUpload:
    """Parse a multipart/form-data request; raise a Problem (and delete the staging file) on any failure."""
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data" or b"boundary" not in params:
        raise Unprocessable("send the job as multipart/form-data with a `file` part")
    length = request.headers.get("content-length")
    if length and length.isdigit() and int(length) > max_bytes + FIELD_OVERHEAD_BYTES:
        raise PayloadTooLarge(f"the request declares {length} bytes; uploads are limited to {max_bytes} bytes",
                              limit=max_bytes)
    staging_dir.mkdir(parents=True, exist_ok=True)
    p = _Parser(staging_dir, max_bytes)
    callbacks = {name: getattr(p, name) for name in (
        "on_part_begin", "on_part_data", "on_part_end", "on_header_field", "on_header_value", "on_header_end",
        "on_headers_finished")}
    parser = python_multipart.MultipartParser(params[b"boundary"], callbacks)
    total = 0
    try:
        async for chunk in request.stream():
            total += len(chunk)
            if total > max_bytes + FIELD_OVERHEAD_BYTES:
                raise PayloadTooLarge(f"the upload exceeds the limit of {max_bytes} bytes", limit=max_bytes)
            parser.write(chunk)
        parser.finalize()
    except ClientDisconnect:
        p.close()
        p.out.discard()
        raise
    except python_multipart.exceptions.MultipartParseError as exc:
        p.close()
        p.out.discard()
        raise Unprocessable(f"malformed multipart body: {exc}") from None
    except BaseException:
        p.close()
        p.out.discard()
        raise
    if p._fh is not None:  # body ended inside the file part
        p.close()
        p.out.discard()
        raise Unprocessable("the multipart body ended before the `file` part was complete")
    return p.out

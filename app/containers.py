"""Container structure checks that read box / chunk / element headers only, never a frame.

MP4/MOV (ISO-BMFF top-level boxes), AVI (the RIFF size) and Matroska/WebM (the EBML header and the Segment's
declared size): a declared size running past the end of the file means the file was cut. Each check returns a
sentence naming the problem, or None. Still images are told from their magic bytes: OpenCV opens a PNG or JPEG
as a "video" of one frame whose frame count is -2^63.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

EBML_MAGIC = b"\x1a\x45\xdf\xa3"
MATROSKA_SEGMENT_ID = b"\x18\x53\x80\x67"


IMAGE_MAGIC = {b"\x89PNG\r\n\x1a\n": "PNG", b"\xff\xd8\xff": "JPEG", b"BM": "BMP", b"II*\x00": "TIFF",
               b"MM\x00*": "TIFF", b"\x00\x00\x00\x0cjP  ": "JPEG 2000"}


def image_of(head: bytes) -> str | None:
    """The still-image format of a file from its first bytes ("PNG", "JPEG", "WebP", ...), None for others.
    GIF is left to OpenCV: an animated GIF is a video to FFmpeg."""
    if head.startswith(b"RIFF") and head[8:12] == b"WEBP":
        return "WebP"
    return next((kind for magic, kind in IMAGE_MAGIC.items() if head.startswith(magic)), None)


def container_of(head: bytes) -> str | None:
    """"mp4", "avi" or "matroska" from the first bytes, None for anything else."""
    if len(head) >= 8 and head[4:8] in (b"ftyp", b"moov", b"mdat", b"free", b"wide"):
        return "mp4"
    if head.startswith(b"RIFF") and head[8:12] == b"AVI ":
        return "avi"
    if head.startswith(EBML_MAGIC):
        return "matroska"
    return None


def mp4_truncation(path: Path, size: int) -> str | None:
    """Walk the top-level ISO-BMFF boxes; a box running past the end of file means the file was cut."""
    with path.open("rb") as fh:
        pos = 0
        while pos + 8 <= size:
            fh.seek(pos)
            box_size, box_type = struct.unpack(">I4s", fh.read(8))
            name = box_type.decode("latin-1")
            if box_size == 1:  # a 64-bit size follows the type
                if pos + 16 > size:
                    return f"box '{name}' at byte {pos} declares a 64-bit size, but the file ends within it"
                box_size = struct.unpack(">Q", fh.read(8))[0]
            elif box_size == 0:
                return None
            if box_size < 8:
                return f"invalid box size {box_size} at byte {pos}"
            if pos + box_size > size:
                return f"box '{name}' at byte {pos} declares {box_size} bytes but only {size - pos} remain"
            pos += box_size
    return None


def riff_truncation(path: Path, size: int) -> str | None:
    with path.open("rb") as fh:
        declared = struct.unpack("<I", fh.read(8)[4:8])[0] + 8
    return None if declared <= size else f"RIFF header declares {declared} bytes, the file has {size}"


def _ebml_vint(fh: BinaryIO) -> tuple[int, bool] | None:
    """An EBML variable-length size: (value, all value bits set = "unknown size"), None if cut or invalid."""
    first = fh.read(1)
    if not first or first[0] == 0:
        return None
    length = 9 - first[0].bit_length()
    rest = fh.read(length - 1)
    if len(rest) != length - 1:
        return None
    value = first[0] & ((1 << (8 - length)) - 1)
    for byte in rest:
        value = (value << 8) | byte
    return value, value == (1 << (7 * length)) - 1


def matroska_truncation(path: Path, size: int) -> str | None:
    """The EBML header, then the Segment: a known Segment size past the end of file means the file was cut."""
    with path.open("rb") as fh:
        fh.seek(len(EBML_MAGIC))
        header = _ebml_vint(fh)
        if header is None or header[1] or fh.tell() + header[0] + 4 > size:
            return "the EBML header is cut short or has an invalid size"
        fh.seek(fh.tell() + header[0])
        if fh.read(4) != MATROSKA_SEGMENT_ID:
            return "the EBML header is not followed by a Matroska Segment"
        segment = _ebml_vint(fh)
        if segment is None:
            return "the Matroska Segment's size is cut short"
        start, (declared, unknown) = fh.tell(), segment
    if not unknown and start + declared > size:
        return f"the Matroska Segment declares {declared} bytes but only {size - start} remain"
    return None


TRUNCATION_CHECKS = {"mp4": mp4_truncation, "avi": riff_truncation, "matroska": matroska_truncation}


def truncation(path: Path, container: str | None) -> str | None:
    """The container's truncation check (None for containers without one)."""
    check = TRUNCATION_CHECKS.get(container or "")
    return check(path, path.stat().st_size) if check else None

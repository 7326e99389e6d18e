"""Admission checks on an uploaded file, run before a job is queued.

The kind is told apart by content (`diffopt_core.jobspec.kind_of_head`: a NumPy `.npz` archive is a ZIP); anything
else must be a video that OpenCV can open. Videos are checked for frame count, fps, size and rotation against the
`ApiSettings` limits, and MP4/MOV/AVI containers for truncation (declared box/chunk sizes larger than the file).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import cv2

from app.problems import InvalidInput, UnsupportedMedia
from app.settings import ApiSettings
from diffopt_core.errors import BundleError, FormatError
from diffopt_core.io.bundle import load_bundle

EBML_MAGIC = b"\x1a\x45\xdf\xa3"


def container_of(head: bytes) -> str | None:
    if len(head) >= 8 and head[4:8] in (b"ftyp", b"moov", b"mdat", b"free", b"wide"):
        return "mp4"
    if head.startswith(b"RIFF") and head[8:12] == b"AVI ":
        return "avi"
    if head.startswith(EBML_MAGIC):
        return "matroska"
    return None


def _mp4_truncation(path: Path, size: int) -> str | None:
    """Walk the top-level ISO-BMFF boxes; a box running past the end of file means the file was cut."""
    with path.open("rb") as fh:
        pos = 0
        while pos + 8 <= size:
            fh.seek(pos)
            box_size, box_type = struct.unpack(">I4s", fh.read(8))
            if box_size == 1:
                box_size = struct.unpack(">Q", fh.read(8))[0]
            elif box_size == 0:
                return None
            if box_size < 8:
                return f"invalid box size {box_size} at byte {pos}"
            if pos + box_size > size:
                return (f"box '{box_type.decode('latin-1')}' at byte {pos} declares {box_size} bytes but only "
                        f"{size - pos} remain")
            pos += box_size
    return None


def _riff_truncation(path: Path, size: int) -> str | None:
    with path.open("rb") as fh:
        declared = struct.unpack("<I", fh.read(8)[4:8])[0] + 8
    return None if declared <= size else f"RIFF header declares {declared} bytes, the file has {size}"


def validate_video(path: Path, head: bytes, settings: ApiSettings) -> dict[str, Any]:
    """Open the video, read its properties and its first frame, and check them against the limits."""
    size = path.stat().st_size
    container = container_of(head)
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            if container is not None:
                raise InvalidInput(f"the {container} container could not be opened: the file is truncated or "
                                   "corrupt (for MP4: the 'moov' index is missing)", reason="corrupt-video")
            raise UnsupportedMedia("the upload is neither a track bundle (.npz) nor a video OpenCV can open",
                                   reason="not-a-video")
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        rotation = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META))) % 360
        ok, _ = cap.read()
        if not ok:
            raise InvalidInput("the video opened but its first frame could not be decoded", reason="corrupt-video")
    finally:
        cap.release()
    cut = _mp4_truncation(path, size) if container == "mp4" else (
        _riff_truncation(path, size) if container == "avi" else None)
    if cut:
        raise InvalidInput(f"the video is truncated: {cut}", reason="truncated-video")
    if rotation in (90, 270):
        width, height = height, width
    info = {"frames": frames, "fps": fps, "width": width, "height": height, "rotation": rotation,
            "duration_s": frames / fps if fps > 0 else None, "container": container}
    _check_video_limits(info, settings)
    return info


def _check_video_limits(info: dict[str, Any], s: ApiSettings) -> None:
    fps, frames = info["fps"], info["frames"]
    if not fps > 0:
        raise InvalidInput("the video does not state a frame rate", reason="video-limits")
    if not s.min_video_fps <= fps <= s.max_video_fps:
        raise InvalidInput(f"frame rate {fps:.3f} fps is outside the accepted range "
                           f"[{s.min_video_fps}, {s.max_video_fps}] fps", reason="video-limits",
                           limit={"min_fps": s.min_video_fps, "max_fps": s.max_video_fps})
    if frames < s.min_video_frames:
        raise InvalidInput(f"the video has {frames} frames, at least {s.min_video_frames} are needed",
                           reason="video-limits", limit={"min_frames": s.min_video_frames})
    if info["duration_s"] > s.max_video_duration_s:
        raise InvalidInput(f"the video lasts {info['duration_s']:.1f} s, the limit is {s.max_video_duration_s} s",
                           reason="video-limits", limit={"max_duration_s": s.max_video_duration_s})
    w, h = info["width"], info["height"]
    if max(w, h) > s.max_video_side or w * h > s.max_video_pixels:
        raise InvalidInput(f"frame size {w}x{h} exceeds the limit ({s.max_video_side} px per side, "
                           f"{s.max_video_pixels} pixels)", reason="video-limits",
                           limit={"max_side": s.max_video_side, "max_pixels": s.max_video_pixels})


def validate_bundle(path: Path) -> dict[str, Any]:
    """The core's bundle schema check; every problem is listed in the 422 answer."""
    try:
        bundle = load_bundle(path)
    except BundleError as exc:
        raise InvalidInput(f"invalid track bundle: {'; '.join(exc.problems)}", reason="invalid-bundle",
                           errors=exc.problems) from None
    except FormatError as exc:
        raise InvalidInput(f"invalid track bundle: {exc}", reason="invalid-bundle", errors=[str(exc)]) from None
    frames = int(bundle.keypoints.shape[0])
    return {"frames": frames, "fps": float(bundle.fps), "width": int(bundle.image_size[0]),
            "height": int(bundle.image_size[1]), "duration_s": frames / float(bundle.fps)}

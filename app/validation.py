"""Admission checks on an uploaded file, run before a job is queued.

The kind is told apart by content (`diffopt_core.jobspec.kind_of_head`: a NumPy `.npz` archive is a ZIP); anything
else must be a video that OpenCV can open. Videos are checked for truncation (app/containers.py), then for the
frame count, fps, size and rotation their container declares against the `ApiSettings` limits, before any frame
is decoded. Bundles are stream-checked (app/archive.py) before NumPy loads them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2

from app.archive import check_npz
from app.containers import container_of, image_of, truncation
from app.problems import InvalidInput, UnsupportedMedia
from app.settings import ApiSettings
from diffopt_core.errors import BundleError, FormatError
from diffopt_core.io.bundle import load_bundle


def validate_video(path: Path, head: bytes, settings: ApiSettings) -> dict[str, Any]:
    """Check the container's structure, then the properties it declares against the limits, and only then decode
    the first frame: an over-limit video is rejected without decoding anything."""
    picture = image_of(head)
    if picture:
        raise UnsupportedMedia(f"the upload is a {picture} image, not a video: post a video or a track bundle "
                               "(.npz)", reason="not-a-video")
    container = container_of(head)
    cut = truncation(path, container)
    if cut:
        raise InvalidInput(f"the video is truncated: {cut}", reason="truncated-video")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            if container is not None:
                raise InvalidInput(f"the {container} container could not be opened: the file is truncated or "
                                   "corrupt (for MP4: the 'moov' index is missing)", reason="corrupt-video")
            raise UnsupportedMedia("the upload is neither a track bundle (.npz) nor a video OpenCV can open",
                                   reason="not-a-video")
        info = _declared_properties(cap, container)
        _check_video_limits(info, settings)
        ok, _ = cap.read()
        if not ok:
            raise InvalidInput("the video opened but its first frame could not be decoded", reason="corrupt-video")
    finally:
        cap.release()
    return info


def _declared_properties(cap: cv2.VideoCapture, container: str | None) -> dict[str, Any]:
    """Frame count, fps, size and rotation as the container states them (nothing decoded)."""
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    fps = float(cap.get(cv2.CAP_PROP_FPS))
    width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    rotation = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META))) % 360
    if rotation in (90, 270):
        width, height = height, width
    return {"frames": frames, "fps": fps, "width": width, "height": height, "rotation": rotation,
            "duration_s": frames / fps if fps > 0 else None, "container": container}


def _check_video_limits(info: dict[str, Any], s: ApiSettings) -> None:
    fps, frames = info["fps"], info["frames"]
    if not fps > 0:
        raise InvalidInput("the video does not state a frame rate", reason="video-limits")
    if not s.min_video_fps <= fps <= s.max_video_fps:
        raise InvalidInput(f"frame rate {fps:.3f} fps is outside the accepted range "
                           f"[{s.min_video_fps}, {s.max_video_fps}] fps", reason="video-limits",
                           limit={"min_fps": s.min_video_fps, "max_fps": s.max_video_fps})
    if frames < 0:  # OpenCV's answer when the container does not say (a PNG, a raw stream)
        raise InvalidInput("the video does not state its frame count; re-mux it into MP4 or MKV",
                           reason="video-limits", limit={"min_frames": s.min_video_frames})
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


def validate_bundle(path: Path, settings: ApiSettings) -> dict[str, Any]:
    """The archive's stream check (app/archive.py), then the core's bundle schema check; every problem is
    listed in the 422 answer."""
    check_npz(path, settings.max_bundle_frames)
    try:
        bundle = load_bundle(path)
    except BundleError as exc:
        raise InvalidInput(f"invalid track bundle: {'; '.join(exc.problems)}", reason="invalid-bundle",
                           errors=exc.problems) from None
    except FormatError as exc:
        raise InvalidInput(f"invalid track bundle: {exc}", reason="invalid-bundle", errors=[str(exc)]) from None
    frames = int(bundle.keypoints.shape[0])
    if frames > settings.max_bundle_frames:
        raise InvalidInput(f"the bundle has {frames} frames, the limit is {settings.max_bundle_frames}",
                           reason="bundle-limits", limit={"max_frames": settings.max_bundle_frames})
    return {"frames": frames, "fps": float(bundle.fps), "width": int(bundle.image_size[0]),
            "height": int(bundle.image_size[1]), "duration_s": frames / float(bundle.fps)}

"""Video decoding with OpenCV: probing, trimming, constant-rate resampling, downscaling.

Frames come out as BGR uint8 arrays already turned upright (OpenCV's FFmpeg backend applies the container's
rotation metadata; `VideoInfo.rotation_deg` reports it). `image_size` is the upright full-resolution (W, H);
each frame is downscaled so that its longer side is at most `max_side` pixels, and `Frame.scale` maps its pixel
coordinates back to full resolution (x_full = x_small * scale). Times are in seconds from the start of the file.
Variable-frame-rate files are resampled to a constant rate by taking, for each output time k / fps, the decoded
frame whose presentation time is nearest (frames are repeated or dropped, never blended).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import cv2
import numpy as np

from diffopt_core.errors import VideoError
from diffopt_core.jobspec import MAX_FPS

T_ = TypeVar("T_")


@dataclass(frozen=True)
class DecodeConfig:
    """What part of the video to decode and at which detection resolution."""

    start_s: float = 0.0
    """First time to keep, seconds."""
    end_s: float | None = None
    """Last time to keep (exclusive), seconds; None = to the end."""
    max_side: int = 640
    """Longer side of the frames handed to detection and odometry, pixels (full-resolution coordinates are kept)."""
    fps: float | None = None
    """Output frame rate; None = the file's nominal rate (or the median frame interval when it has none)."""
    max_frames: int = 20_000
    """Refuse clips that would produce more output frames than this."""


@dataclass(frozen=True)
class VideoInfo:
    """What the container says, plus what decoding found."""

    path: str
    image_size: tuple[int, int]
    """Upright full-resolution (W, H) in pixels."""
    fps: float
    """Nominal frame rate, frames per second."""
    frame_count: int
    """Frames the container declares (may be 0 when unknown)."""
    duration_s: float
    rotation_deg: int
    """Rotation metadata of the container (0, 90, 180, 270); already applied to decoded frames."""
    backend: str


@dataclass(frozen=True)
class Frame:
    """One output frame on the constant-rate grid."""

    index: int
    """Output frame index (0-based after trimming)."""
    time_s: float
    """Presentation time of the decoded frame used, seconds."""
    image: np.ndarray
    """(h, w, 3) BGR uint8, downscaled."""
    scale: float
    """Full-resolution pixels per downscaled pixel."""


def _open(path: str | Path) -> cv2.VideoCapture:
    p = Path(path)
    if not p.is_file():
        raise VideoError(f"{p}: no such file")
    cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        raise VideoError(f"{p}: not a readable video (OpenCV/FFmpeg could not open it; is it truncated or not a video?)")
    return cap


def probe_video(path: str | Path) -> VideoInfo:
    """Open the file, read its metadata and its first frame; raises VideoError when it cannot be decoded."""
    cap = _open(path)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise VideoError(f"{path}: opened but no frame could be decoded (truncated or unsupported codec)")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        count = int(max(0.0, cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0.0))
        rotation = int(round(cap.get(cv2.CAP_PROP_ORIENTATION_META) or 0.0)) % 360
        backend = cap.getBackendName()
    finally:
        cap.release()
    if not (0.0 < fps <= MAX_FPS):
        fps = 0.0
    h, w = frame.shape[:2]
    duration = count / fps if fps > 0 and count > 0 else 0.0
    return VideoInfo(str(path), (int(w), int(h)), fps, count, duration, rotation, backend)


def resample_stream(items: Iterable[tuple[float, T_]], fps: float, start_s: float = 0.0,
                    end_s: float | None = None) -> Iterator[tuple[int, float, T_]]:
    """Nearest-neighbour resampling of a timestamped stream onto the grid start_s + k / fps (k = 0, 1, ...,
    up to end_s, exclusive, or half a period past the last item). Yields (k, item time, item); an item is
    repeated when the stream stalls and skipped when it bursts. A grid time exactly between two items takes the
    earlier. Item times must not decrease; only one item is held at a time."""
    k = 0
    stop = np.inf if end_s is None else end_s - 1e-9
    prev: tuple[float, T_] | None = None

    def emit_until(limit_t: float, item: tuple[float, T_]) -> Iterator[tuple[int, float, T_]]:
        nonlocal k
        while True:
            grid_t = start_s + k / fps
            if grid_t > limit_t + 1e-9 or grid_t >= stop:
                return
            yield k, item[0], item[1]
            k += 1

    for ts, payload in items:
        if prev is not None:
            ts = max(ts, prev[0])
            yield from emit_until(0.5 * (prev[0] + ts), prev)
            if start_s + k / fps >= stop:
                return
        prev = (ts, payload)
    if prev is not None:
        yield from emit_until(prev[0] + 0.5 / fps - 1e-6, prev)


def resample_indices(timestamps_s: np.ndarray, fps: float, start_s: float = 0.0,
                     end_s: float | None = None) -> np.ndarray:
    """For each output grid time, the index of the decoded frame `resample_stream` picks."""
    picked = resample_stream(((float(t), i) for i, t in enumerate(timestamps_s)), fps, start_s, end_s)
    return np.array([i for _, _, i in picked], dtype=np.int64)


def output_fps(info: VideoInfo, config: DecodeConfig) -> float:
    """The constant output rate: the configured one, else the nominal one."""
    if config.fps is not None:
        if not (0.0 < config.fps <= MAX_FPS):
            raise VideoError(f"requested fps {config.fps} is outside (0, {MAX_FPS:g}]")
        return float(config.fps)
    if info.fps <= 0:
        raise VideoError(f"{info.path}: the file declares no frame rate; pass an explicit fps")
    return info.fps


def _downscale(image: np.ndarray, max_side: int) -> tuple[np.ndarray, float]:
    h, w = image.shape[:2]
    s = max(h, w) / float(max_side)
    if s <= 1.0:
        return image, 1.0
    small = cv2.resize(image, (int(round(w / s)), int(round(h / s))), interpolation=cv2.INTER_AREA)
    return small, max(h, w) / float(max(small.shape[:2]))


def _check_trim(info: VideoInfo, config: DecodeConfig) -> None:
    if config.start_s < 0:
        raise VideoError(f"start time {config.start_s} s is negative")
    if config.end_s is not None and config.end_s <= config.start_s:
        raise VideoError(f"end time {config.end_s} s is not after start time {config.start_s} s")
    if info.duration_s > 0 and config.start_s >= info.duration_s:
        raise VideoError(f"start time {config.start_s} s is past the end of the video ({info.duration_s:.2f} s)")
    if config.max_side < 64:
        raise VideoError(f"max_side {config.max_side} px is below the minimum of 64 px")


def expected_frames(info: VideoInfo, config: DecodeConfig) -> int:
    """Output frames the trimmed clip should produce, from the container's duration (0 when unknown)."""
    fps = output_fps(info, config)
    end = info.duration_s if config.end_s is None else min(config.end_s, info.duration_s or config.end_s)
    return max(0, int(np.ceil((end - config.start_s) * fps - 1e-6)))


def iter_frames(path: str | Path, config: DecodeConfig = DecodeConfig(), info: VideoInfo | None = None) -> Iterator[Frame]:
    """Decode, trim and resample to the constant output rate, one downscaled frame at a time.

    Raises VideoError for unreadable files, for trims outside the video, when the clip would exceed
    `config.max_frames`, and when decoding stops well before the declared frame count (truncated file)."""
    info = info or probe_video(path)
    _check_trim(info, config)
    fps = output_fps(info, config)
    n_expected = expected_frames(info, config)
    if n_expected > config.max_frames:
        raise VideoError(f"{path}: the clip has {n_expected} frames at {fps:g} fps, over the limit of "
                         f"{config.max_frames}; trim it with start/end")
    cap = _open(path)
    counter = {"decoded": 0}

    def decoded_frames() -> Iterator[tuple[float, np.ndarray]]:
        while True:
            ok, image = cap.read()
            if not ok or image is None:
                return
            counter["decoded"] += 1
            yield float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0, image

    out_index = 0
    try:
        if config.start_s > 0:
            cap.set(cv2.CAP_PROP_POS_MSEC, max(0.0, config.start_s - 1.0) * 1000.0)
        for k, ts, image in resample_stream(decoded_frames(), fps, config.start_s, config.end_s):
            if k >= config.max_frames:
                raise VideoError(f"{path}: more than {config.max_frames} output frames; trim it with start/end")
            small, scale = _downscale(image, config.max_side)
            yield Frame(k, ts, small, scale)
            out_index = k + 1
    finally:
        cap.release()
    decoded = counter["decoded"]
    if out_index == 0:
        raise VideoError(f"{path}: no frame decoded between {config.start_s} s and "
                         f"{'the end' if config.end_s is None else f'{config.end_s} s'}")
    if n_expected > 0 and out_index < n_expected - max(2, int(0.05 * n_expected)):
        raise VideoError(f"{path}: decoding stopped after {out_index} of {n_expected} expected frames "
                         f"({decoded} decoded); the file looks truncated or damaged")

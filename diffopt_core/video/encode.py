"""Frames -> MP4 (OpenCV's FFmpeg writer, MPEG-4 part 2 'mp4v'), for the rendered benchmark videos.

Deterministic: the same frames give the same bytes (no timestamps are written into the file by this writer).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2

from diffopt_core.errors import VideoError
from diffopt_core.io.atomic import write_atomic


def write_mp4(frames: Sequence[Path], path: str | Path, fps: float) -> None:
    """Encode image files (all the same size) into an MP4 at `fps`, written atomically."""
    if not frames:
        raise VideoError("no frames to encode")
    first = cv2.imread(str(frames[0]), cv2.IMREAD_COLOR)
    if first is None:
        raise VideoError(f"cannot read frame {frames[0]}")
    h, w = first.shape[:2]

    def encode(tmp: Path) -> None:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise VideoError(f"OpenCV cannot write an MP4 at {tmp}")
        try:
            for f in frames:
                img = cv2.imread(str(f), cv2.IMREAD_COLOR)
                if img is None or img.shape[:2] != (h, w):
                    raise VideoError(f"frame {f} is missing or not {w}x{h}")
                writer.write(img)
        finally:
            writer.release()

    write_atomic(path, encode)

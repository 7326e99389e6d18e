"""Visual previews of a recovered motion: a top-down trajectory plot (PNG) and a skeleton overlay video.

World: right-handed, +Y up, metres. The plot looks down -Y: X to the right, +Z towards the bottom of the image
(a true top view, not a mirror image). Camera: OpenCV pinhole, `x_cam = R_cam_from_world @ x_world + t`, pixels
with the origin at the top-left corner. The overlay draws the 22 canonical joints projected through the refined
per-frame camera onto the input video (when given) or onto a blank canvas of the motion's image size.
Videos: `.mp4` is H.264 (libx264 in PyAV's own FFmpeg), yuv420p, with the index (moov) before the data
(faststart), so browsers play it as it downloads; `.gif` is written by Pillow.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from diffopt_core.body.canonical import JOINT_NAMES, NUM_JOINTS, PARENTS
from diffopt_core.errors import ConfigError, FormatError, VideoError
from diffopt_core.geometry.arrays import project_points
from diffopt_core.io.atomic import write_atomic


@dataclass(frozen=True)
class PreviewConfig:
    """Size and look of the preview video."""

    max_width: int = 640
    """The video is scaled down so that it is at most this many pixels wide."""
    max_frames: int = 900
    """At most this many frames are written (30 s at 30 fps); longer motions are cut."""
    background: tuple[int, int, int] = (40, 40, 40)
    """BGR colour of the blank canvas used when no input video is given."""
    line_width: int = 2
    """Bone thickness in output pixels."""
    crf: int = 23
    """H.264 constant rate factor of the MP4 (0-51, lower is better and larger; 23 is x264's default)."""


def plot_trajectory_png(motion: Any, path: str | Path, dpi: int = 110) -> None:
    """Top-down plot of the pelvis trajectory and the camera centres (PNG), with start and end marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = np.asarray(motion.root_trans, dtype=np.float64)
    cam = camera_centres(motion)
    if root.ndim != 2 or root.shape[1] != 3 or root.shape[0] < 1 or not np.isfinite(root).all():
        raise FormatError(f"root_trans must be (T, 3) and finite, got shape {root.shape}")
    fig, ax = plt.subplots(figsize=(6, 6), dpi=dpi)
    ax.plot(root[:, 0], root[:, 2], color="tab:blue", lw=2, label="pelvis (root) trajectory")
    ax.plot(cam[:, 0], cam[:, 2], color="tab:orange", lw=1.5, ls="--", label="camera centre")
    ax.scatter(root[:1, 0], root[:1, 2], color="tab:green", zorder=3, label="start")
    ax.scatter(root[-1:, 0], root[-1:, 2], color="tab:red", zorder=3, label="end")
    ax.scatter(cam[:1, 0], cam[:1, 2], color="tab:green", marker="s", s=18, zorder=3)  # the camera's start and end,
    ax.scatter(cam[-1:, 0], cam[-1:, 2], color="tab:red", marker="s", s=18, zorder=3)  # so which way it went shows
    heading = np.asarray(motion.local_rotmats, dtype=np.float64)[:, 0, :, 2]  # body +Z in the world
    step = max(1, len(root) // 12)
    ax.quiver(root[::step, 0], root[::step, 2], heading[::step, 0], heading[::step, 2], color="tab:blue",
              alpha=0.5, angles="xy", scale_units="xy", scale=4.0, width=0.004)
    ax.set_aspect("equal", adjustable="datalim")
    ax.invert_yaxis()  # looking down -Y with X to the right puts +Z at the bottom
    ax.set_xlabel("X (m, body left at start)")
    ax.set_ylabel("Z (m, initial heading; pointing down = top view)")
    dist = float(np.linalg.norm(np.diff(root[:, [0, 2]], axis=0), axis=1).sum())
    ax.set_title(f"Top view: {len(root)} frames at {float(motion.fps):g} fps, path {dist:.2f} m")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(path), format="png", metadata={"Software": f"diffopt {motion.software_version}"})
    plt.close(fig)


def camera_centres(motion: Any) -> np.ndarray:
    """(T, 3) camera centres in the world: C = -R^T t."""
    R = np.asarray(motion.cam_R, dtype=np.float64)
    t = np.asarray(motion.cam_t, dtype=np.float64)
    return -np.einsum("tji,tj->ti", R, t)


def project_joints(motion: Any) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (T, 22, 2) of the world joints and a (T, 22) mask of joints in front of the camera."""
    X = np.asarray(motion.joints_world, dtype=np.float64)
    R = np.asarray(motion.cam_R, dtype=np.float64)
    t = np.asarray(motion.cam_t, dtype=np.float64)
    K = np.asarray(motion.cam_intrinsics, dtype=np.float64)
    T = X.shape[0]
    if X.shape != (T, NUM_JOINTS, 3) or R.shape != (T, 3, 3) or t.shape != (T, 3) or K.shape != (T, 4):
        raise FormatError(f"need joints_world (T,22,3), cam_R (T,3,3), cam_t (T,3), cam_intrinsics (T,4); got "
                          f"{X.shape}, {R.shape}, {t.shape}, {K.shape}")
    uv, z = project_points(X, R, t, K)
    return uv, z > 1e-3


def write_overlay_video(motion: Any, path: str | Path, video: str | Path | None = None,
                        config: PreviewConfig = PreviewConfig()) -> int:
    """The skeleton projected through the refined camera over `video` (or a blank canvas); returns frames written.

    The video's frames are matched to the motion's frames by index (the fit runs on every decoded frame); a video
    whose size differs from the motion's `image_size` is scaled to it.
    """
    import cv2

    if config.max_width < 16 or config.max_frames < 1 or config.line_width < 1 or not 0 <= config.crf <= 51:
        raise ConfigError("preview max_width must be >= 16, max_frames >= 1, line_width >= 1 and crf in [0, 51]")
    path = Path(path)
    if path.suffix.lower() not in (".mp4", ".gif"):
        raise ConfigError(f"preview video must end in .mp4 or .gif, got {path.name!r}")
    uv, front = project_joints(motion)
    W, H = (int(v) for v in np.asarray(motion.image_size).reshape(2))
    scale = min(1.0, config.max_width / W)
    out_w, out_h = max(2, int(round(W * scale)) // 2 * 2), max(2, int(round(H * scale)) // 2 * 2)
    sx, sy = out_w / W, out_h / H
    n = min(uv.shape[0], config.max_frames)
    cap = None
    if video is not None:
        cap = cv2.VideoCapture(str(video))
        if not cap.isOpened():
            raise VideoError(f"cannot open the input video {str(video)!r} for the preview")
    frames = (_overlay_frame(cv2, cap, uv[i] * (sx, sy), front[i], f"{i + 1}/{uv.shape[0]}", out_w, out_h, config)
              for i in range(n))
    try:
        if path.suffix.lower() == ".mp4":
            write_atomic(path, lambda tmp: _write_h264(frames, tmp, float(motion.fps), (out_w, out_h), config.crf))
        else:
            _write_gif([f[:, :, ::-1].copy() for f in frames], path, float(motion.fps))
        return n
    finally:
        if cap is not None:
            cap.release()


def _overlay_frame(cv2: Any, cap: Any, uv: np.ndarray, front: np.ndarray, label: str, w: int, h: int,
                   config: PreviewConfig) -> np.ndarray:
    canvas = _background(cap, w, h, config)
    _draw_skeleton(cv2, canvas, uv, front, config.line_width)
    cv2.putText(canvas, label, (8, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return canvas


def _write_h264(frames: Any, path: Path, fps: float, size: tuple[int, int], crf: int) -> None:
    """BGR frames of `size` (W, H, both even) -> H.264 yuv420p MP4 with faststart. PyAV's wheel brings its own
    FFmpeg with libx264, so no system encoder is needed (OpenCV's mp4v does not play in browsers)."""
    import av

    with av.open(str(path), mode="w", format="mp4", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": str(crf), "preset": "veryfast"}
        for frame in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="bgr24")))
        container.mux(stream.encode(None))


def _background(cap: Any, w: int, h: int, config: PreviewConfig) -> np.ndarray:
    import cv2

    if cap is not None:
        ok, frame = cap.read()
        if ok and frame is not None:
            return cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
    canvas = np.empty((h, w, 3), np.uint8)
    canvas[:] = config.background
    return canvas


_LEFT = tuple(j for j, n in enumerate(JOINT_NAMES) if n.startswith("left_"))
_RIGHT = tuple(j for j, n in enumerate(JOINT_NAMES) if n.startswith("right_"))


def _draw_skeleton(cv2: Any, img: np.ndarray, uv: np.ndarray, front: np.ndarray, width: int) -> None:
    h, w = img.shape[:2]
    lim = 4 * max(h, w)  # keep far-off projections from overflowing OpenCV's int coordinates
    pts = np.clip(np.round(uv), -lim, lim).astype(int)
    for j in range(1, NUM_JOINTS):
        k = PARENTS[j]
        if front[j] and front[k]:
            colour = (80, 200, 255) if j in _LEFT else (255, 160, 60) if j in _RIGHT else (120, 255, 120)
            cv2.line(img, tuple(pts[k]), tuple(pts[j]), colour, width, cv2.LINE_AA)
    for j in range(NUM_JOINTS):
        if front[j]:
            cv2.circle(img, tuple(pts[j]), width + 1, (255, 255, 255), -1, cv2.LINE_AA)


def _write_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for f in frames]
    write_atomic(path, lambda tmp: images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], loop=0,
                                                  duration=max(20, int(round(1000.0 / fps)))))

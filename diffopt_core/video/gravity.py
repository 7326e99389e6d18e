"""World up direction for a tracked video, and the gravity-aligned world frame of the bundle.

Odometry gives cameras relative to the first camera (OpenCV axes: x right, y down, z forward). The bundle's world
is that first camera turned so that world +Y is the estimated up direction and world +Z is the first camera's
viewing direction made horizontal; its origin is the first camera's centre. Up is estimated from the person:
the mean direction from the ankle midpoint to the shoulder midpoint over the first `window_s` seconds with a
detection, each frame's vector carried into the first camera by the odometry rotation. It is used when at least
`min_frames` frames are available and it lies within `max_tilt_deg` of the first camera's -y (a person standing
or walking upright in a roughly level shot); otherwise up = the first camera's -y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from diffopt_core.video.keypoints import MP_INDEX


@dataclass(frozen=True)
class GravityConfig:
    """How the world up direction is chosen."""

    source: str = "person"
    """'person' (from the body's uprightness, falling back to the camera) or 'camera' (first camera's -y)."""
    window_s: float = 2.0
    """Seconds of detected frames at the start used for the person's up direction."""
    min_frames: int = 5
    """Fewer detected frames than this in the window fall back to the camera."""
    max_tilt_deg: float = 30.0
    """A person-derived up further than this from the camera's -y is not trusted."""


def person_up_vectors(world_cam: np.ndarray) -> np.ndarray:
    """(T, 33, 3) camera-frame landmarks -> (T, 3) unit ankle-midpoint-to-shoulder-midpoint directions (NaN if absent)."""
    m = MP_INDEX
    sho = 0.5 * (world_cam[:, m["left_shoulder"]] + world_cam[:, m["right_shoulder"]])
    ank = 0.5 * (world_cam[:, m["left_ankle"]] + world_cam[:, m["right_ankle"]])
    v = sho - ank
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def estimate_up(world_cam: np.ndarray, present: np.ndarray, R_cam_from_cam0: np.ndarray, fps: float,
                config: GravityConfig = GravityConfig()) -> tuple[np.ndarray, str]:
    """Up direction (3,) in the first camera's frame and which source gave it ('person' or 'camera')."""
    camera_up = np.array([0.0, -1.0, 0.0])
    if config.source == "camera":
        return camera_up, "camera"
    if config.source != "person":
        from diffopt_core.errors import ConfigError  # noqa: PLC0415

        raise ConfigError(f"gravity source {config.source!r} is not 'person' or 'camera'")
    idx = np.flatnonzero(present)
    if idx.size == 0:
        return camera_up, "camera"
    idx = idx[idx <= idx[0] + config.window_s * fps]
    ups = person_up_vectors(world_cam[idx])
    ups = np.einsum("tji,tj->ti", R_cam_from_cam0[idx], ups)  # into the first camera: R^T v
    ups = ups[np.isfinite(ups).all(1)]
    if len(ups) < config.min_frames:
        return camera_up, "camera"
    up = ups.mean(0)
    up /= np.linalg.norm(up)
    if np.degrees(np.arccos(np.clip(up @ camera_up, -1.0, 1.0))) > config.max_tilt_deg:
        return camera_up, "camera"
    return up, "person"


def world_from_up(up_cam0: np.ndarray) -> np.ndarray:
    """R_cam0_from_world (3, 3) whose world +Y is `up_cam0` and world +Z the first camera's forward made level."""
    y = up_cam0 / np.linalg.norm(up_cam0)
    fwd = np.array([0.0, 0.0, 1.0])
    z = fwd - (fwd @ y) * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.stack((x, y, z), axis=1)


def align_cameras(R_cam_from_cam0: np.ndarray, t_cam_from_cam0: np.ndarray,
                  R_cam0_from_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-express cameras relative to the first camera as R_cam_from_world, t_cam_from_world."""
    return R_cam_from_cam0 @ R_cam0_from_world, t_cam_from_cam0.copy()

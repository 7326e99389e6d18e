"""Metric camera translation from the floor: the camera's height over the ground plane, measured twice.

Monocular odometry knows its translation only up to scale. The floor fixes it. Between a keyframe and a later
frame (x1 = R x0 + t), background points on a plane n . x0 = h induce the homography
x1 ~ (R + t m^T) x0 with m = n / h, which is linear in m once R and t are known:
    (x1 x t) (x0 . m) = -(x1 x R x0)         (x0, x1 bearing vectors)
so the ground plane follows from the tracked points in the lower half of the image (RANSAC over 3-point
solutions, the plane's normal within `max_tilt_deg` of the camera's down axis). Its distance h is the camera's
height in units of that frame's translation. The person stands on the same floor, and the front-end knows the
person's soles in metres in the camera frame (MediaPipe's metric landmarks placed by the perspective solve), so
h_metres / h_units is the frame's translation in metres. Chaining the metric relative translations through the
odometry's keyframes gives a metric camera path (`metric_camera_path`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from diffopt_core.geometry.arrays import pixels_to_rays


@dataclass(frozen=True)
class GroundConfig:
    """Ground-plane fit between a keyframe and the current frame (pixels of the downscaled frames)."""

    lower_share: float = 0.5
    """Points below this share of the image height are candidates (the floor is below the horizon)."""
    min_points: int = 20
    """Fewer candidate points (or inliers) than this: no plane."""
    min_inlier_share: float = 0.4
    """...and the plane must explain this share of the candidates."""
    inlier_px: float = 1.5
    """Transfer error of the plane's homography below which a point is on the plane."""
    max_tilt_deg: float = 50.0
    """The plane's normal is within this of the camera's down axis (+y): a floor, not a wall."""
    ransac_iters: int = 200
    """3-point samples."""
    min_translation_px: float = 2.0
    """The plane's parallax between the frames (median transfer against the rotation alone) must reach this."""
    min_frames: int = 5
    """A metric path needs this many frames with a measured scale."""
    smoothing_s: float = 0.1
    """Gaussian sigma of the metric camera centres, seconds."""


def plane_from_points(b0: np.ndarray, b1: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Least-squares m (..., 3) with b1 ~ (R + t m^T) b0 for (..., N, 3) bearing vectors (module docstring)."""
    A = np.cross(b1, t)[..., :, None] * b0[..., None, :]  # (..., N, 3, 3): (b1 x t)(b0 . m)
    rhs = -np.cross(b1, b0 @ R.T)  # (..., N, 3)
    A = A.reshape(*A.shape[:-3], -1, 3)
    rhs = rhs.reshape(*rhs.shape[:-2], -1)
    AtA = np.swapaxes(A, -1, -2) @ A + 1e-12 * np.eye(3)
    return np.linalg.solve(AtA, (np.swapaxes(A, -1, -2) @ rhs[..., None]))[..., 0]


def _transfer_px(b0: np.ndarray, q1: np.ndarray, H: np.ndarray, f: float) -> np.ndarray:
    """Pixel distance between b0 mapped by H (..., 3, 3) and the normalised points q1 (N, 2), (..., N)."""
    q = b0 @ np.swapaxes(H, -1, -2)
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.linalg.norm(q[..., :2] / q[..., 2:3] - q1, axis=-1) * f
    return np.where(q[..., 2] > 1e-6, err, np.inf)


def fit_ground_plane(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                     image_height: int, config: GroundConfig, rng: np.random.Generator) -> np.ndarray | None:
    """m = n / h (3,) of the floor in the keyframe camera, in the units of t; None when no floor is seen.

    p0, p1 (N, 2) matched pixels in the keyframe and the current frame, K (3, 3), x1 = R x0 + t.
    """
    lower = p1[:, 1] > config.lower_share * image_height
    if lower.sum() < config.min_points:
        return None
    b0, b1 = pixels_to_rays(p0[lower], K), pixels_to_rays(p1[lower], K)
    q1 = b1[:, :2] / b1[:, 2:3]  # normalised image coordinates
    f = float(K[0, 0])
    if np.median(_transfer_px(b0, q1, R, f)) < config.min_translation_px:
        return None
    n = len(b0)
    idx = np.argsort(rng.random((config.ransac_iters, n)), axis=1)[:, :3]
    ms = plane_from_points(b0[idx], b1[idx], R, t)  # (B, 3)
    on_plane = _transfer_px(b0, q1, R + t[None, :, None] * ms[:, None, :], f) < config.inlier_px  # (B, N)
    inliers = on_plane[int(on_plane.sum(1).argmax())]
    if inliers.sum() < max(config.min_points, config.min_inlier_share * n):
        return None
    m = plane_from_points(b0[inliers], b1[inliers], R, t)
    norm = float(np.linalg.norm(m))
    if not np.isfinite(norm) or norm <= 1e-9 or m[1] / norm < np.cos(np.radians(config.max_tilt_deg)):
        return None
    return m


def frame_scale(m_key: np.ndarray, R: np.ndarray, t: np.ndarray, soles_cam: np.ndarray) -> float:
    """Metres per unit of the frame's translation t (x1 = R x0 + t, the plane m_key = n / h in the keyframe camera in
    units of |t|): the current camera's metric height over the plane through the lowest sole (soles_cam (K, 3),
    metres, current camera) divided by its height in units."""
    h_key = 1.0 / np.linalg.norm(m_key)
    n_cur = R @ (m_key * h_key)
    h_units = h_key + float(n_cur @ t)
    h_metres = float((soles_cam @ n_cur).max())
    if h_units <= 1e-9 or h_metres <= 0:
        return float("nan")
    return h_metres / h_units


def metric_camera_path(R: np.ndarray, t: np.ndarray, keyframe: np.ndarray, scale: np.ndarray,
                       config: GroundConfig = GroundConfig(), smoothing_frames: float = 0.0
                       ) -> tuple[np.ndarray, dict] | None:
    """(T, 3) metric t_cam_from_world from odometry poses R (T, 3, 3), t (T, 3), the keyframe each pose was measured
    against (T,) and per-frame metres per unit (T,) (NaN where unmeasured; those take the median of their keyframe
    segment, else the clip's); None when fewer than `config.min_frames` frames are measured. The metric centres are
    smoothed by a Gaussian of `smoothing_frames` (each frame's scale is measured alone, so it jitters)."""
    ok = np.isfinite(scale) & (scale > 0)
    if ok.sum() < config.min_frames:
        return None
    overall = float(np.median(scale[ok]))
    C = -np.einsum("tji,tj->ti", R, t)
    C_m = np.zeros_like(C)
    used = np.empty(len(C))
    for k in np.unique(keyframe):
        seg = keyframe == k
        measured = seg & ok
        used[seg] = np.where(ok[seg], scale[seg], np.median(scale[measured]) if measured.any() else overall)
    for i in range(len(C)):
        k = int(keyframe[i])
        if k == i:
            continue  # the first frame (keyframe 0) sits at the origin; later keyframes were reached from theirs
        C_m[i] = C_m[k] + used[i] * (C[i] - C[k])
    if smoothing_frames > 0:
        C_m = gaussian_filter1d(C_m, smoothing_frames, axis=0, mode="nearest")
    t_m = -np.einsum("tij,tj->ti", R, C_m)
    spread = np.percentile(scale[ok], [25, 75])
    return t_m, {"frames_measured": int(ok.sum()), "median_m_per_unit": overall,
                 "iqr_ratio": float(spread[1] / max(spread[0], 1e-12))}


def floor_scales(R: np.ndarray, t: np.ndarray, keyframe: np.ndarray, ground_m: np.ndarray,
                 soles_cam: np.ndarray) -> np.ndarray:
    """(T,) metres per unit of each frame's translation from its keyframe (`frame_scale`); NaN where the floor or
    the soles (T, K, 3, metres, NaN where unseen) are missing."""
    out = np.full(len(t), np.nan)
    for i in np.flatnonzero(np.isfinite(ground_m).all(1)):
        soles = soles_cam[i][np.isfinite(soles_cam[i]).all(1)]
        if len(soles) == 0:
            continue
        k = int(keyframe[i])
        R_rel = R[i] @ R[k].T
        out[i] = frame_scale(ground_m[i], R_rel, t[i] - R_rel @ t[k], soles)
    return out

"""The NumPy (float64, no torch) side of the geometry, for the readers, the video front-end, the exports and the
evaluation; the differentiable twins are `geometry.rotations` (torch) and `CameraRefinement.project`.

Rotations act on column vectors (x' = R x), angles are radians unless a name says degrees. Camera: OpenCV
pinhole, x_cam = R @ x_world + t, +Z forward; intrinsics (fx, fy, cx, cy) or a 3x3 K.
"""

from __future__ import annotations

import numpy as np


def axis_angle_to_rotmat(aa: np.ndarray) -> np.ndarray:
    """(..., 3) radians -> (..., 3, 3) (Rodrigues)."""
    theta = np.linalg.norm(aa, axis=-1, keepdims=True)
    axis = aa / np.maximum(theta, 1e-12)
    x, y, z = np.moveaxis(axis, -1, 0)
    zero = np.zeros_like(x)
    K = np.stack((zero, -z, y, z, zero, -x, -y, x, zero), -1).reshape(aa.shape[:-1] + (3, 3))
    s, c = np.sin(theta)[..., None], np.cos(theta)[..., None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def axis_rotmat(axis: str, rad: np.ndarray) -> np.ndarray:
    """(...,) radians about "X", "Y" or "Z" -> (..., 3, 3), right-handed (the other two axes j, k turn by +rad)."""
    rad = np.asarray(rad, dtype=np.float64)
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.zeros(rad.shape + (3, 3))
    c, s = np.cos(rad), np.sin(rad)
    R[..., i, i] = 1.0
    R[..., j, j], R[..., k, k], R[..., j, k], R[..., k, j] = c, c, -s, s
    return R


def euler_deg_to_rotmat(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """(..., k) degrees about the axes in `order` (k letters of XYZ) -> R = R_order[0] @ ... @ R_order[k-1]."""
    rad = np.deg2rad(np.asarray(angles_deg, dtype=np.float64))
    if not order:
        return np.broadcast_to(np.eye(3), rad.shape[:-1] + (3, 3)).copy()
    R = axis_rotmat(order[0], rad[..., 0])
    for k in range(1, len(order)):
        R = R @ axis_rotmat(order[k], rad[..., k])
    return R


def kabsch_rotations(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rotations (B, 3, 3) with R @ src_i ~ dst_i for point or bearing sets (B, N, 3) (no translation)."""
    H = src.transpose(0, 2, 1) @ dst
    U, _, Vt = np.linalg.svd(H)
    V, Ut = Vt.transpose(0, 2, 1), U.transpose(0, 2, 1)
    V[:, :, 2] *= np.sign(np.linalg.det(V @ Ut))[:, None]
    return V @ Ut


def project_points(points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 3) world points, (T, 3, 3), (T, 3), (T, 4) fx fy cx cy -> (T, N, 2) pixels and (T, N) depths.

    Depths are returned so that each caller applies its own policy to points behind the camera; depths within
    1e-6 m of zero are divided as 1e-6, so the result is always finite.
    """
    xc = np.einsum("tij,tnj->tni", R, points) + t[:, None]
    z = xc[..., 2]
    zs = np.where(np.abs(z) < 1e-6, 1e-6, z)
    u = K[:, None, 0] * xc[..., 0] / zs + K[:, None, 2]
    v = K[:, None, 1] * xc[..., 1] / zs + K[:, None, 3]
    return np.stack((u, v), -1), z


def pixels_to_rays(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixels, 3x3 K -> (N, 3) unit bearing rays in the camera frame."""
    rays = np.concatenate((points, np.ones((len(points), 1))), axis=1) @ np.linalg.inv(K).T
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def rays_to_pixels(rays: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) rays in front of the camera, 3x3 K -> (N, 2) pixels."""
    p = rays @ K.T
    return p[:, :2] / p[:, 2:3]


def fill_gaps(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, D) per-frame values with a (T,) mask of the frames to keep -> (T, D) with the others linearly
    interpolated in time (held constant before the first and after the last valid frame)."""
    t = np.arange(len(values))
    return np.stack([np.interp(t, t[valid], values[valid, k]) for k in range(values.shape[1])], axis=1)

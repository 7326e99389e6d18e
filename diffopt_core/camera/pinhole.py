"""Per-frame OpenCV pinhole projection in NumPy (the differentiable one is `CameraRefinement.project`).

x_cam = R @ x_world + t, +Z forward; u = fx x / z + cx, v = fy y / z + cy. Depths are returned so that each caller
applies its own policy to points behind the camera.
"""

from __future__ import annotations

import numpy as np


def project_points(points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 3) world points, (T, 3, 3), (T, 3), (T, 4) fx fy cx cy -> (T, N, 2) pixels and (T, N) depths.

    Depths within 1e-6 m of zero are divided as 1e-6, so the result is always finite.
    """
    xc = np.einsum("tij,tnj->tni", R, points) + t[:, None]
    z = xc[..., 2]
    zs = np.where(np.abs(z) < 1e-6, 1e-6, z)
    u = K[:, None, 0] * xc[..., 0] / zs + K[:, None, 2]
    v = K[:, None, 1] * xc[..., 1] / zs + K[:, None, 3]
    return np.stack((u, v), -1), z

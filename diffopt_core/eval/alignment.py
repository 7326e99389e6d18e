"""Point-set alignment and input checks shared by every metric.

Pure NumPy, float64. Points are (N, 3) or (T, J, 3) arrays in metres. An alignment maps the prediction onto the
ground truth: ``gt ≈ s * R @ pred + t`` (Umeyama 1991), with ``R`` a proper rotation (det +1).
World frame of the protocols: right-handed, +Y up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from diffopt_core.errors import DiffoptError

UP_AXIS = 1
"""Index of the world up axis (+Y)."""


class EvalInputError(DiffoptError):
    """Arrays handed to a metric have the wrong shape, length, or hold non-finite values."""

    code = "invalid_eval_input"


@dataclass(frozen=True)
class Similarity:
    """gt ≈ scale * rotation @ pred + translation."""

    scale: float
    """Isotropic scale (1.0 for a rigid fit)."""
    rotation: np.ndarray
    """(3, 3) proper rotation."""
    translation: np.ndarray
    """(3,) translation, metres."""

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (..., 3) points."""
        return self.scale * points @ self.rotation.T + self.translation


def check_points(name: str, x: np.ndarray, ndim: int = 3) -> np.ndarray:
    """Return `x` as float64, raising EvalInputError unless it is finite with shape (..., 3) of rank `ndim`."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != ndim or arr.shape[-1] != 3:
        want = "(T, J, 3)" if ndim == 3 else "(N, 3)" if ndim == 2 else f"rank {ndim} with last dim 3"
        raise EvalInputError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise EvalInputError(f"{name}: contains NaN or Inf")
    return arr


def check_pair(pred: np.ndarray, gt: np.ndarray, ndim: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Check that prediction and ground truth are finite point arrays of one shape."""
    p, g = check_points("pred", pred, ndim), check_points("gt", gt, ndim)
    if p.shape != g.shape:
        raise EvalInputError(f"pred and gt shapes differ: {p.shape} vs {g.shape}")
    return p, g


def check_valid(valid: np.ndarray | None, num_frames: int) -> np.ndarray:
    """A (T,) boolean frame mask; None means every frame. At least one frame must be valid."""
    if valid is None:
        return np.ones(num_frames, dtype=bool)
    mask = np.asarray(valid)
    if mask.shape != (num_frames,):
        raise EvalInputError(f"valid: expected shape ({num_frames},), got {mask.shape}")
    mask = mask.astype(bool)
    if not mask.any():
        raise EvalInputError("valid: no frame is valid, nothing to evaluate")
    return mask


def umeyama(pred: np.ndarray, gt: np.ndarray, with_scale: bool = True) -> Similarity:
    """Least-squares similarity (or rigid, `with_scale=False`) taking (N, 3) `pred` onto (N, 3) `gt`."""
    p, g = check_pair(pred, gt, ndim=2)
    if p.shape[0] < 2:
        raise EvalInputError(f"umeyama needs at least 2 points, got {p.shape[0]}")
    mu_p, mu_g = p.mean(0), g.mean(0)
    pc, gc = p - mu_p, g - mu_g
    cov = gc.T @ pc / p.shape[0]
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var_p = (pc * pc).sum() / p.shape[0]
    scale = float(np.trace(np.diag(S) @ D) / var_p) if with_scale and var_p > 1e-12 else 1.0
    t = mu_g - scale * R @ mu_p
    return Similarity(scale=scale, rotation=R, translation=t)


def procrustes_per_frame(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Align each frame of (T, J, 3) `pred` to `gt` with its own similarity (batched Umeyama). Returns (T, J, 3)."""
    p, g = check_pair(pred, gt)
    mu_p, mu_g = p.mean(1, keepdims=True), g.mean(1, keepdims=True)
    pc, gc = p - mu_p, g - mu_g
    cov = np.einsum("tji,tjk->tik", gc, pc)
    U, S, Vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    sign[sign == 0] = 1.0
    D = np.broadcast_to(np.eye(3), cov.shape).copy()
    D[:, 2, 2] = sign
    R = U @ D @ Vt
    var_p = (pc * pc).sum((1, 2))
    scale = np.einsum("ti,tii->t", S, D) / np.maximum(var_p, 1e-12)
    return scale[:, None, None] * np.einsum("tik,tjk->tji", R, pc) + mu_g


def heading_from_hips(joints: np.ndarray, left_hip: int = 1, right_hip: int = 2) -> np.ndarray:
    """(T, J, 3) joints -> (T,) yaw about +Y of the body's forward axis, radians.

    The body faces +Z with its left towards +X, so forward = (left_hip - right_hip) x up; yaw = atan2(fx, fz),
    the same angle as `geometry.rotations.heading_angle` gives for the root rotation.
    """
    across = joints[:, left_hip] - joints[:, right_hip]
    fwd_x, fwd_z = -across[:, 2], across[:, 0]
    return np.arctan2(fwd_x, fwd_z)


def heading_from_rotmats(R_world_from_root: np.ndarray) -> np.ndarray:
    """(T, 3, 3) root rotations -> (T,) yaw of the rotated +Z axis about +Y, radians."""
    R = np.asarray(R_world_from_root, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise EvalInputError(f"root rotations: expected shape (T, 3, 3), got {R.shape}")
    return np.arctan2(R[:, 0, 2], R[:, 2, 2])


def yaw_matrix(angle: float) -> np.ndarray:
    """Rotation by `angle` radians about +Y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

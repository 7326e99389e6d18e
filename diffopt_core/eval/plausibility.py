"""Plausibility metrics that need no ground truth (usable on real videos).

Motion: (T, J, 3) canonical joints in a gravity-aligned world, +Y up, metres, floor at y = `ground_y` (0 in a
`motion.npz`). Camera: OpenCV pinhole, x_cam = R_cam_from_world @ x_world + t, intrinsics (fx, fy, cx, cy) in
pixels. Keypoints: (T, K, 3) x, y in pixels and confidence; confidence 0 = not detected.
Outputs: mm, mm/frame, pixels; jitter in 10 m/s^3 (see `protocols.jitter`).
"""

from __future__ import annotations

import numpy as np

from diffopt_core.body.canonical import FOOT_JOINTS, PARENTS
from diffopt_core.eval.alignment import UP_AXIS, EvalInputError, check_points
from diffopt_core.eval.metrics import M_TO_MM
from diffopt_core.eval.protocols import jitter
from diffopt_core.geometry.arrays import project_points

__all__ = ["foot_contacts", "foot_skating", "ground_penetration", "bone_length_std", "reprojection_error",
           "project", "jitter"]


def foot_contacts(joints: np.ndarray, ground_y: float = 0.0, height_m: float = 0.05,
                  foot_joints: tuple[int, ...] = FOOT_JOINTS) -> np.ndarray:
    """(T-1, F) predicted contacts: a step t -> t+1 is in contact when the foot point is within `height_m` of
    the floor on both frames. Speed is not part of the rule, so a foot sliding along the floor still counts."""
    j = check_points("joints", joints)
    low = j[:, list(foot_joints), UP_AXIS] - ground_y < height_m
    return low[1:] & low[:-1]


def foot_skating(joints: np.ndarray, contacts: np.ndarray | None = None, ground_y: float = 0.0,
                 foot_joints: tuple[int, ...] = FOOT_JOINTS) -> float:
    """Mean horizontal displacement (mm/frame) of foot points on contact steps; NaN if there is no contact.

    `contacts` (T-1, F) marks steps t -> t+1 in contact; by default `foot_contacts` decides.
    """
    j = check_points("joints", joints)
    f = j[:, list(foot_joints)]
    if contacts is None:
        contacts = foot_contacts(j, ground_y, foot_joints=foot_joints)
    contacts = np.asarray(contacts, dtype=bool)
    if contacts.shape != (j.shape[0] - 1, f.shape[1]):
        raise EvalInputError(f"contacts: expected shape ({j.shape[0] - 1}, {f.shape[1]}), got {contacts.shape}")
    d = np.diff(f, axis=0)
    d[..., UP_AXIS] = 0.0
    horiz = np.linalg.norm(d, axis=-1)
    if not contacts.any():
        return float("nan")
    return float(horiz[contacts].mean() * M_TO_MM)


def ground_penetration(joints: np.ndarray, ground_y: float = 0.0,
                       foot_joints: tuple[int, ...] = FOOT_JOINTS) -> float:
    """Mean depth below the floor (mm) over every foot point and frame, counting points above the floor as 0."""
    j = check_points("joints", joints)
    depth = np.maximum(0.0, ground_y - j[:, list(foot_joints), UP_AXIS])
    return float(depth.mean() * M_TO_MM)


def bone_length_std(joints: np.ndarray, parents: tuple[int, ...] = PARENTS) -> float:
    """Mean over bones of the standard deviation over frames of the bone length, mm (0 for a rigid skeleton)."""
    j = check_points("joints", joints)
    if j.shape[1] != len(parents):
        raise EvalInputError(f"joints: expected {len(parents)} joints, got {j.shape[1]}")
    child = [c for c, p in enumerate(parents) if p >= 0]
    lengths = np.linalg.norm(j[:, child] - j[:, [parents[c] for c in child]], axis=-1)
    return float(lengths.std(0).mean() * M_TO_MM)


def project(points_world: np.ndarray, cam_R: np.ndarray, cam_t: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """(T, N, 3) world points -> (T, N, 2) pixels with a per-frame pinhole camera; points behind it give NaN."""
    x = check_points("points_world", points_world)
    R, t, K = np.asarray(cam_R, float), np.asarray(cam_t, float), np.asarray(intrinsics, float)
    T = x.shape[0]
    if R.shape != (T, 3, 3) or t.shape != (T, 3) or K.shape != (T, 4):
        raise EvalInputError(f"camera: expected (T,3,3), (T,3), (T,4) with T={T}, got {R.shape}, {t.shape}, {K.shape}")
    uv, z = project_points(x, R, t, K)
    uv[z <= 1e-6] = np.nan
    return uv


def reprojection_error(points_world: np.ndarray, cam_R: np.ndarray, cam_t: np.ndarray, intrinsics: np.ndarray,
                       keypoints: np.ndarray, min_confidence: float = 0.3) -> float:
    """Mean pixel distance between projected 3D keypoints and detections with confidence >= `min_confidence`.

    Undetected keypoints (and frames with no detection at all) are ignored; a point behind the camera counts as
    missing. Raises EvalInputError when nothing is left to compare.
    """
    uv = project(points_world, cam_R, cam_t, intrinsics)
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape != uv.shape[:2] + (3,):
        raise EvalInputError(f"keypoints: expected shape {uv.shape[:2] + (3,)}, got {kp.shape}")
    use = (kp[..., 2] >= min_confidence) & np.all(np.isfinite(kp[..., :2]), -1) & np.all(np.isfinite(uv), -1)
    if not use.any():
        raise EvalInputError(f"reprojection error: no keypoint with confidence >= {min_confidence}")
    return float(np.linalg.norm(uv[use] - kp[..., :2][use], axis=-1).mean())

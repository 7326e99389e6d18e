"""MediaPipe world landmarks -> canonical 22 joints in the camera frame -> initial articulation.

Frames: MediaPipe world landmarks are metric and camera-aligned (x right, y down, z forward), centred on the
hips; they are turned onto the viewing ray through the hip centre (MediaPipe sees a crop, so its orientation is
relative to that ray) and then are in the OpenCV camera frame up to a translation. The canonical joints are built
from them: hips, knees, ankles, shoulders, elbows, wrists directly; feet at the ball of the foot (70% of the way
from heel to toe tip); head at the ear midpoint; pelvis, spines, neck and collars placed from the rest skeleton's
torso through a hip frame (lower torso) and a shoulder frame (upper torso), so the spine bends and twists with the
body. `diffopt_core.body.ik.joints_to_local_rotmats` then gives local rotations whose root rotation is
R_cam_from_pelvis (bundle convention). Frames without a person take the nearest detected frame's rotations.
"""

from __future__ import annotations

import numpy as np
import torch

from diffopt_core.body.canonical import JOINT_INDEX, NUM_JOINTS
from diffopt_core.body.ik import joints_to_local_rotmats
from diffopt_core.video.keypoints import MP_INDEX

_J = JOINT_INDEX
_M = MP_INDEX
DIRECT_LANDMARKS = {
    "left_hip": "left_hip", "right_hip": "right_hip", "left_knee": "left_knee", "right_knee": "right_knee",
    "left_ankle": "left_ankle", "right_ankle": "right_ankle", "left_shoulder": "left_shoulder",
    "right_shoulder": "right_shoulder", "left_elbow": "left_elbow", "right_elbow": "right_elbow",
    "left_wrist": "left_wrist", "right_wrist": "right_wrist"}
"""Canonical joint -> the MediaPipe landmark it is taken from as it is (the body's subject estimate measures these)."""
_LOWER = ("pelvis", "spine1")
_UPPER = ("spine3", "neck", "left_collar", "right_collar")


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def torso_frame(left: np.ndarray, right: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(..., 3) left/right points and an up vector -> (..., 3, 3) columns (body left, up, forward)."""
    y = _normalize(up)
    x = left - right
    x = _normalize(x - (x * y).sum(-1, keepdims=True) * y)
    z = np.cross(x, y)
    return np.stack((x, y, z), axis=-1)


def ray_rotation(pixel: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """(T, 2) pixels, (T, 4) fx, fy, cx, cy -> (T, 3, 3) smallest rotation taking +Z onto the pixel's ray."""
    ray = np.stack(((pixel[:, 0] - intrinsics[:, 2]) / intrinsics[:, 0],
                    (pixel[:, 1] - intrinsics[:, 3]) / intrinsics[:, 1], np.ones(len(pixel))), axis=-1)
    ray = _normalize(ray)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, ray)
    c = ray[:, 2]
    K = np.zeros((len(ray), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 0], K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = -v[:, 2], v[:, 1], v[:, 2], -v[:, 0], -v[:, 1], v[:, 0]
    return np.eye(3) + K + (K @ K) / (1.0 + c)[:, None, None]


def landmarks_to_canonical_joints(world: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """(T, 33, 3) camera-frame landmarks, (22, 3) rest joints -> (T, 22, 3) canonical joints, same frame."""
    lm = np.asarray(world, dtype=np.float64)
    rest = np.asarray(rest_joints, dtype=np.float64)
    T = lm.shape[0]
    out = np.zeros((T, NUM_JOINTS, 3))
    for j_name, m_name in DIRECT_LANDMARKS.items():
        out[:, _J[j_name]] = lm[:, _M[m_name]]
    for side in ("left", "right"):
        heel, toe = lm[:, _M[f"{side}_heel"]], lm[:, _M[f"{side}_foot_index"]]
        ankle = out[:, _J[f"{side}_ankle"]]
        out[:, _J[f"{side}_foot"]] = ankle + foot_bone(toe - heel, out[:, _J[f"{side}_knee"]] - ankle, rest, side)
    out[:, _J["head"]] = 0.5 * (lm[:, _M["left_ear"]] + lm[:, _M["right_ear"]])
    hip_mid = 0.5 * (lm[:, _M["left_hip"]] + lm[:, _M["right_hip"]])
    sho_mid = 0.5 * (lm[:, _M["left_shoulder"]] + lm[:, _M["right_shoulder"]])
    r_hip_mid = 0.5 * (rest[_J["left_hip"]] + rest[_J["right_hip"]])
    r_sho_mid = 0.5 * (rest[_J["left_shoulder"]] + rest[_J["right_shoulder"]])
    scale = np.linalg.norm(sho_mid - hip_mid, axis=-1) / np.linalg.norm(r_sho_mid - r_hip_mid)
    up = sho_mid - hip_mid
    f_hip = torso_frame(lm[:, _M["left_hip"]], lm[:, _M["right_hip"]], up)
    f_sho = torso_frame(lm[:, _M["left_shoulder"]], lm[:, _M["right_shoulder"]], up)
    r_hip = torso_frame(rest[_J["left_hip"]], rest[_J["right_hip"]], r_sho_mid - r_hip_mid)
    r_sho = torso_frame(rest[_J["left_shoulder"]], rest[_J["right_shoulder"]], r_sho_mid - r_hip_mid)

    def place(name: str, frame: np.ndarray, rest_frame: np.ndarray, origin: np.ndarray, r_origin: np.ndarray) -> np.ndarray:
        local = rest_frame.T @ (rest[_J[name]] - r_origin)
        return origin + scale[:, None] * (frame @ local)

    for name in _LOWER:
        out[:, _J[name]] = place(name, f_hip, r_hip, hip_mid, r_hip_mid)
    for name in _UPPER:
        out[:, _J[name]] = place(name, f_sho, r_sho, sho_mid, r_sho_mid)
    lower = place("spine2", f_hip, r_hip, hip_mid, r_hip_mid)
    upper = place("spine2", f_sho, r_sho, sho_mid, r_sho_mid)
    out[:, _J["spine2"]] = 0.5 * (lower + upper)
    return out


def foot_bone(sole: np.ndarray, shin: np.ndarray, rest_joints: np.ndarray, side: str) -> np.ndarray:
    """(T, 3) heel-to-toe and ankle-to-knee vectors -> (T, 3) ankle-to-foot bones.

    In the rest pose the bone is h along the (flat) sole direction and v along up; the same h and v are laid
    along the observed sole and the part of the shin orthogonal to it, so the foot's pitch is the sole's.
    """
    bone = rest_joints[_J[f"{side}_foot"]] - rest_joints[_J[f"{side}_ankle"]]
    h, v = float(np.hypot(bone[0], bone[2])), float(bone[1])
    s = _normalize(sole)
    u = _normalize(shin - (shin * s).sum(-1, keepdims=True) * s)
    return h * s + v * u


def fill_missing(values: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Copy each absent frame's values from the nearest present frame; (T, ...) arrays."""
    if present.all() or not present.any():
        return values
    idx = np.flatnonzero(present)
    nearest = idx[np.abs(np.arange(len(present))[:, None] - idx[None, :]).argmin(1)]
    return values[nearest]


def initial_articulation(world_cam: np.ndarray, present: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """(T, 33, 3) camera-frame landmarks -> (T, 22, 3, 3) local rotations, [:, 0] = R_cam_from_pelvis.

    Absent frames copy the nearest present frame; with no present frame at all, an upright body facing the
    camera (R_cam_from_pelvis = diag(1, -1, -1)) in the rest pose."""
    T = world_cam.shape[0]
    out = np.tile(np.eye(3), (T, NUM_JOINTS, 1, 1))
    out[:, 0] = np.diag([1.0, -1.0, -1.0])
    if not present.any():
        return out
    joints = landmarks_to_canonical_joints(world_cam[present], rest_joints)
    with torch.no_grad():
        local = joints_to_local_rotmats(torch.from_numpy(joints), torch.as_tensor(rest_joints, dtype=torch.float64))
    out[present] = local.numpy()
    return fill_missing(out, present)


def solve_root_translation(world_cam: np.ndarray, image: np.ndarray, intrinsics: np.ndarray,
                           min_visibility: float = 0.5) -> np.ndarray:
    """Translation t (T, 3) placing camera-frame landmarks X + t on their 2D detections (linear least squares on
    the pinhole equations, weighted by visibility). NaN where fewer than 6 landmarks are usable or depth <= 0.3 m."""
    T = world_cam.shape[0]
    t_out = np.full((T, 3), np.nan)
    for t in range(T):
        X, uv, w = world_cam[t], image[t, :, :2], image[t, :, 2]
        ok = np.isfinite(X).all(1) & np.isfinite(uv).all(1) & (w >= min_visibility)
        if ok.sum() < 6:
            continue
        fx, fy, cx, cy = intrinsics[t]
        du, dv = uv[ok, 0] - cx, uv[ok, 1] - cy
        n = int(ok.sum())
        A = np.zeros((2 * n, 3))
        b = np.zeros(2 * n)
        A[:n, 0], A[:n, 2], b[:n] = fx, -du, du * X[ok, 2] - fx * X[ok, 0]
        A[n:, 1], A[n:, 2], b[n:] = fy, -dv, dv * X[ok, 2] - fy * X[ok, 1]
        sw = np.sqrt(np.concatenate((w[ok], w[ok])))
        sol, *_ = np.linalg.lstsq(A * sw[:, None], b * sw, rcond=None)
        if sol[2] > 0.3:
            t_out[t] = sol
    return t_out

"""Camera-frame (local) metrics: MPJPE, PA-MPJPE, MPVPE, acceleration error.

Inputs are (T, J, 3) joint positions (or (T, V, 3) vertices) in metres, in any common frame (usually the camera
frame); outputs are millimetres (accel error: mm/frame^2). The root for centring is the pelvis taken as the
mid-point of the two hip joints (canonical joints 1 and 2), as in `../shared/ref/metrics.md`.
`valid` is an optional (T,) mask; frames where it is False (e.g. no detection) are left out of every mean.
"""

from __future__ import annotations

import numpy as np

from diffopt_core.eval.alignment import EvalInputError, check_pair, check_points, check_valid, procrustes_per_frame

M_TO_MM = 1000.0
LEFT_HIP, RIGHT_HIP = 1, 2


def mid_hip(joints: np.ndarray) -> np.ndarray:
    """(T, J, 3) canonical joints -> (T, 3) mid-point of the hips."""
    j = check_points("joints", joints)
    if j.shape[1] < 3:
        raise EvalInputError(f"joints: need the canonical layout (at least 3 joints), got {j.shape[1]}")
    return 0.5 * (j[:, LEFT_HIP] + j[:, RIGHT_HIP])


def per_frame_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(T, N, 3) -> (T,) mean point distance per frame, mm."""
    return np.linalg.norm(pred - gt, axis=-1).mean(-1) * M_TO_MM


def mpjpe(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Mean per-joint position error after subtracting each skeleton's mid-hip, mm."""
    p, g = check_pair(pred, gt)
    mask = check_valid(valid, p.shape[0])
    pc = p - mid_hip(p)[:, None]
    gc = g - mid_hip(g)[:, None]
    return float(per_frame_error(pc, gc)[mask].mean())


def pa_mpjpe(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> float:
    """MPJPE after a per-frame similarity (Procrustes with scale) alignment of pred onto gt, mm."""
    p, g = check_pair(pred, gt)
    mask = check_valid(valid, p.shape[0])
    aligned = procrustes_per_frame(p[mask], g[mask])
    return float(per_frame_error(aligned, g[mask]).mean())


def mpvpe(pred_vertices: np.ndarray, gt_vertices: np.ndarray, pred_joints: np.ndarray, gt_joints: np.ndarray,
          valid: np.ndarray | None = None) -> float:
    """Mean per-vertex error after subtracting each body's mid-hip joint, mm. Both meshes must share a topology."""
    pv, gv = check_pair(pred_vertices, gt_vertices)
    pj, gj = check_pair(pred_joints, gt_joints)
    if pv.shape[0] != pj.shape[0]:
        raise EvalInputError(f"vertices have {pv.shape[0]} frames but joints have {pj.shape[0]}")
    mask = check_valid(valid, pv.shape[0])
    pc = pv - mid_hip(pj)[:, None]
    gc = gv - mid_hip(gj)[:, None]
    return float(per_frame_error(pc, gc)[mask].mean())


def accel_error(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Mean norm of the difference of second differences of mid-hip-centred joints, mm/frame^2.

    A second difference at frame t uses frames t-1, t, t+1 and counts only when all three are valid.
    """
    p, g = check_pair(pred, gt)
    mask = check_valid(valid, p.shape[0])
    if p.shape[0] < 3:
        raise EvalInputError(f"accel error needs at least 3 frames, got {p.shape[0]}")
    pc = p - mid_hip(p)[:, None]
    gc = g - mid_hip(g)[:, None]
    acc_p = pc[2:] - 2 * pc[1:-1] + pc[:-2]
    acc_g = gc[2:] - 2 * gc[1:-1] + gc[:-2]
    ok = mask[2:] & mask[1:-1] & mask[:-2]
    if not ok.any():
        raise EvalInputError("accel error: no three consecutive valid frames")
    return float(per_frame_error(acc_p, acc_g)[ok].mean())

"""World-frame protocols: "glamr" (G-MPJPE, G-MPVPE) and "emdb2" (W-MPJPE100, WA-MPJPE100, RTE, jitter, sliding).

Inputs: (T, J, 3) canonical joints (or vertices) in a gravity-aligned world, right-handed, +Y up, metres; the
ground truth and the prediction may use different world origins and headings (the protocols remove that).
Outputs: mm, RTE in %, jitter in units of 10 m/s^3.

Choices where reference evaluators differ (`../shared/ref/metrics.md`):
- glamr: non-overlapping 250-frame windows, a short last window evaluated as it is; the heading comes from the
  root rotation when given, else from the hip line; the root is the pelvis joint (index 0); errors are averaged
  over all valid frames (frame-weighted), not per window.
- emdb2: non-overlapping 100-frame chunks; a short last chunk (>= 2 frames) is evaluated on its own, never merged;
  the W fit uses the first two valid frames of a chunk; RTE uses the pelvis joint (GVHMR/TRAM), a rigid fit of
  the whole trajectory, and is NaN when the ground-truth path is shorter than 1 cm; jitter is computed on the raw
  predicted world joints of the whole sequence; foot sliding uses the canonical ankle and foot joints.
  Nothing is smoothed.
"""

from __future__ import annotations

import numpy as np

from diffopt_core.body.canonical import FOOT_JOINTS
from diffopt_core.eval.alignment import (
    EvalInputError,
    check_pair,
    check_valid,
    heading_from_hips,
    heading_from_rotmats,
    umeyama,
    yaw_matrix,
)
from diffopt_core.eval.metrics import M_TO_MM, per_frame_error

GLAMR_WINDOW = 250
EMDB_CHUNK = 100
ROOT = 0


def windows(num_frames: int, size: int, min_len: int = 1) -> list[slice]:
    """Non-overlapping windows of `size` frames; the last may be shorter and is dropped if under `min_len`."""
    if size < 1:
        raise EvalInputError(f"window size must be >= 1, got {size}")
    out = [slice(s, min(s + size, num_frames)) for s in range(0, num_frames, size)]
    return [w for w in out if w.stop - w.start >= min_len]


def canonicalize_window(points: np.ndarray, root_xyz: np.ndarray, heading: float) -> np.ndarray:
    """Express (T, N, 3) points in the frame whose origin is `root_xyz` on the ground plane, heading `heading`."""
    origin = np.array([root_xyz[0], 0.0, root_xyz[2]])
    R = yaw_matrix(-heading)
    return (points - origin) @ R.T


def _headings(joints: np.ndarray, root_R: np.ndarray | None) -> np.ndarray:
    if root_R is None:
        return heading_from_hips(joints)
    h = heading_from_rotmats(root_R)
    if h.shape[0] != joints.shape[0]:
        raise EvalInputError(f"root rotations have {h.shape[0]} frames but joints have {joints.shape[0]}")
    return h


def glamr_errors(pred_points: np.ndarray, gt_points: np.ndarray, pred_joints: np.ndarray, gt_joints: np.ndarray,
                 pred_root_R: np.ndarray | None = None, gt_root_R: np.ndarray | None = None,
                 valid: np.ndarray | None = None, window: int = GLAMR_WINDOW) -> np.ndarray:
    """Per-frame glamr-protocol errors (mm) of `points` (joints or vertices); NaN on invalid frames."""
    pp, gp = check_pair(pred_points, gt_points)
    pj, gj = check_pair(pred_joints, gt_joints)
    if pp.shape[0] != pj.shape[0]:
        raise EvalInputError(f"points have {pp.shape[0]} frames but joints have {pj.shape[0]}")
    mask = check_valid(valid, pp.shape[0])
    hp, hg = _headings(pj, pred_root_R), _headings(gj, gt_root_R)
    err = np.full(pp.shape[0], np.nan)
    for w in windows(pp.shape[0], window):
        idx = np.flatnonzero(mask[w]) + w.start
        if idx.size == 0:
            continue
        f = idx[0]
        cp = canonicalize_window(pp[w], pj[f, ROOT], hp[f])
        cg = canonicalize_window(gp[w], gj[f, ROOT], hg[f])
        err[w] = per_frame_error(cp, cg)
    err[~mask] = np.nan
    return err


def g_mpjpe(pred: np.ndarray, gt: np.ndarray, pred_root_R: np.ndarray | None = None,
            gt_root_R: np.ndarray | None = None, valid: np.ndarray | None = None, window: int = GLAMR_WINDOW) -> float:
    """G-MPJPE (glamr protocol) over canonical joints, mm."""
    return float(np.nanmean(glamr_errors(pred, gt, pred, gt, pred_root_R, gt_root_R, valid, window)))


def g_mpvpe(pred_vertices: np.ndarray, gt_vertices: np.ndarray, pred_joints: np.ndarray, gt_joints: np.ndarray,
            pred_root_R: np.ndarray | None = None, gt_root_R: np.ndarray | None = None,
            valid: np.ndarray | None = None, window: int = GLAMR_WINDOW) -> float:
    """G-MPVPE (glamr protocol), mm; the window frame comes from the joints, the error from the vertices."""
    e = glamr_errors(pred_vertices, gt_vertices, pred_joints, gt_joints, pred_root_R, gt_root_R, valid, window)
    return float(np.nanmean(e))


def _chunk_errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, fit_first_two: bool,
                  chunk: int) -> np.ndarray:
    err = np.full(pred.shape[0], np.nan)
    for w in windows(pred.shape[0], chunk, min_len=2):
        idx = np.flatnonzero(mask[w]) + w.start
        if idx.size < 2:
            continue
        fit_idx = idx[:2] if fit_first_two else idx
        sim = umeyama(pred[fit_idx].reshape(-1, 3), gt[fit_idx].reshape(-1, 3), with_scale=True)
        err[idx] = per_frame_error(sim.apply(pred[idx]), gt[idx])
    return err


def _chunked_mpjpe(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None, chunk: int, first_two: bool,
                   name: str) -> float:
    p, g = check_pair(pred, gt)
    mask = check_valid(valid, p.shape[0])
    e = _chunk_errors(p, g, mask, first_two, chunk)
    if np.all(np.isnan(e)):
        raise EvalInputError(f"{name}: no chunk has 2 valid frames")
    return float(np.nanmean(e))


def w_mpjpe100(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None, chunk: int = EMDB_CHUNK) -> float:
    """W-MPJPE100: per 100-frame chunk, a similarity fitted on the first two frames, applied to the chunk; mm."""
    return _chunked_mpjpe(pred, gt, valid, chunk, True, "W-MPJPE100")


def wa_mpjpe100(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None, chunk: int = EMDB_CHUNK) -> float:
    """WA-MPJPE100: per 100-frame chunk, a similarity fitted on all its frames; mm."""
    return _chunked_mpjpe(pred, gt, valid, chunk, False, "WA-MPJPE100")


def rte_percent(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Root translation error: rigid fit of the whole pelvis trajectory, mean error / GT path length, in %."""
    p, g = check_pair(pred, gt)
    mask = check_valid(valid, p.shape[0])
    pr, gr = p[mask, ROOT], g[mask, ROOT]
    if pr.shape[0] < 2:
        raise EvalInputError("RTE needs at least 2 valid frames")
    length = float(np.linalg.norm(np.diff(gr, axis=0), axis=-1).sum())
    if length < 0.01:
        return float("nan")
    sim = umeyama(pr, gr, with_scale=False)
    return float(np.linalg.norm(sim.apply(pr) - gr, axis=-1).mean() / length * 100.0)


def jitter(pred: np.ndarray, fps: float) -> float:
    """Mean norm of the third difference of predicted joints x fps^3, in units of 10 m/s^3."""
    p = check_pair(pred, pred)[0]
    if fps <= 0:
        raise EvalInputError(f"fps must be > 0, got {fps}")
    if p.shape[0] < 4:
        raise EvalInputError(f"jitter needs at least 4 frames, got {p.shape[0]}")
    d3 = p[3:] - 3 * p[2:-1] + 3 * p[1:-2] - p[:-3]
    return float(np.linalg.norm(d3, axis=-1).mean() * fps ** 3 / 10.0)


def foot_sliding(pred: np.ndarray, gt: np.ndarray, threshold_m: float = 0.01,
                 foot_joints: tuple[int, ...] = FOOT_JOINTS) -> float:
    """Mean predicted per-frame displacement (mm) of foot points on frames where the GT point moves < 1 cm/frame.

    Returns NaN when the ground truth never has a foot at rest.
    """
    p, g = check_pair(pred, gt)
    if p.shape[0] < 2:
        raise EvalInputError(f"foot sliding needs at least 2 frames, got {p.shape[0]}")
    fj = list(foot_joints)
    dg = np.linalg.norm(np.diff(g[:, fj], axis=0), axis=-1)
    dp = np.linalg.norm(np.diff(p[:, fj], axis=0), axis=-1)
    still = dg < threshold_m
    if not still.any():
        return float("nan")
    return float(dp[still].mean() * M_TO_MM)


"""Hand-computed cases for the local metrics, the glamr and emdb2 protocols and the plausibility metrics.

Every expected number is derived in the comment beside it; inputs are metres, +Y up.
"""

from __future__ import annotations

import numpy as np
import pytest

from diffopt_core.eval import metrics as M
from diffopt_core.eval import plausibility as P
from diffopt_core.eval import protocols as W
from diffopt_core.eval.alignment import EvalInputError, umeyama, yaw_matrix

J = 22


def skeleton(T: int = 5, seed: int = 0) -> np.ndarray:
    """A (T, 22, 3) pose sequence: random joints with the hips at x = +-0.1 (left hip at +X, facing +Z)."""
    rng = np.random.default_rng(seed)
    base = rng.normal(0.0, 0.3, (J, 3)) + np.array([0.0, 1.0, 0.0])
    base[0] = (0.0, 0.9, 0.0)
    base[1], base[2] = (0.1, 0.9, 0.0), (-0.1, 0.9, 0.0)
    wiggle = rng.normal(0.0, 0.02, (T, J, 3))
    return base[None] + wiggle


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def walking(T: int, step: float = 0.01, seed: int = 0) -> np.ndarray:
    """Skeleton walking along +Z by `step` m/frame."""
    x = skeleton(T, seed)
    x[..., 2] += step * np.arange(T)[:, None]
    return x


# --- local metrics ---------------------------------------------------------------------------------------------

def test_mpjpe_ignores_translation_and_is_in_mm():
    gt = skeleton()
    assert M.mpjpe(gt + np.array([3.0, -1.0, 7.0]), gt) == pytest.approx(0.0, abs=1e-9)
    pred = gt.copy()
    pred[:, 15, 0] += 0.1  # head moved 10 cm: 100 mm on 1 of 22 joints
    assert M.mpjpe(pred, gt) == pytest.approx(100.0 / J)


def test_mpjpe_valid_mask_drops_frames():
    gt = skeleton(4)
    pred = gt.copy()
    pred[0, 15] += 5.0  # garbage on an undetected frame
    pred[1:, 15, 1] += 0.022  # 22 mm on one joint -> 1 mm mean
    assert M.mpjpe(pred, gt, valid=np.array([False, True, True, True])) == pytest.approx(1.0)
    with pytest.raises(EvalInputError, match="no frame is valid"):
        M.mpjpe(pred, gt, valid=np.zeros(4, bool))


def test_pa_mpjpe_removes_similarity_but_not_reflection():
    gt = skeleton()
    R = yaw_matrix(0.7) @ rot_x(0.3)
    pred = 2.0 * gt @ R.T + np.array([1.0, 2.0, 3.0])
    assert M.pa_mpjpe(pred, gt) == pytest.approx(0.0, abs=1e-6)
    # scale 2 about the mid-hip: after centring, pred - gt = (p - c), so MPJPE = mean |p - c|.
    c = 0.5 * (gt[:, 1] + gt[:, 2])
    scaled = c[:, None] + 2.0 * (gt - c[:, None])
    expect = np.linalg.norm(gt - c[:, None], axis=-1).mean() * 1000
    assert M.mpjpe(scaled, gt) == pytest.approx(expect)
    mirrored = gt * np.array([-1.0, 1.0, 1.0])
    assert M.pa_mpjpe(mirrored, gt) > 10.0


def test_mpvpe_uses_joint_mid_hip():
    gt_j = skeleton()
    gt_v = gt_j[:, :10] + 0.05
    pred_j, pred_v = gt_j + 1.0, gt_v + 1.0
    assert M.mpvpe(pred_v, gt_v, pred_j, gt_j) == pytest.approx(0.0, abs=1e-9)
    pred_v = pred_v.copy()
    pred_v[:, 3, 2] += 0.03  # 30 mm on 1 of 10 vertices
    assert M.mpvpe(pred_v, gt_v, pred_j, gt_j) == pytest.approx(3.0)


def test_accel_error_single_spike():
    gt = np.repeat(skeleton(1), 5, axis=0)
    pred = gt.copy()
    pred[2, 15, 0] += 0.01  # second differences at frames 1,2,3: d, -2d, d -> (10 + 20 + 10) / 3 / 22 mm
    assert M.accel_error(pred, gt) == pytest.approx(40.0 / 3.0 / J)
    # frame 1 invalid: only the difference centred on frame 3 (frames 2,3,4) survives -> 10 / 22
    assert M.accel_error(pred, gt, valid=np.array([1, 0, 1, 1, 1], bool)) == pytest.approx(10.0 / J)


def test_shape_errors_are_clear():
    with pytest.raises(EvalInputError, match=r"expected shape \(T, J, 3\)"):
        M.mpjpe(np.zeros((4, 22)), np.zeros((4, 22)))
    with pytest.raises(EvalInputError, match="shapes differ"):
        M.mpjpe(np.zeros((4, 22, 3)), np.zeros((5, 22, 3)))
    bad = skeleton()
    bad[0, 0, 0] = np.nan
    with pytest.raises(EvalInputError, match="NaN"):
        M.mpjpe(bad, skeleton())


# --- glamr -------------------------------------------------------------------------------------------------------

def test_glamr_removes_first_frame_heading_and_horizontal_root_only():
    gt = walking(60)
    R = yaw_matrix(1.1)
    pred = gt @ R.T + np.array([5.0, 0.0, -2.0])  # heading + horizontal offset: removed
    assert W.g_mpjpe(pred, gt) == pytest.approx(0.0, abs=1e-6)
    # vertical offset is kept (+Y is up): 0.2 m on every joint = 200 mm. A Z-up implementation would remove it.
    assert W.g_mpjpe(gt + np.array([0.0, 0.2, 0.0]), gt) == pytest.approx(200.0)
    # a yaw about Z (a roll in a Y-up world) is not removed
    c, s = np.cos(0.5), np.sin(0.5)
    roll = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert W.g_mpjpe(gt @ roll.T, gt) > 100.0


def test_glamr_heading_from_root_rotations():
    gt = walking(30)
    R = yaw_matrix(-0.8)
    pred = gt @ R.T
    eye = np.repeat(np.eye(3)[None], 30, 0)
    assert W.g_mpjpe(pred, gt, pred_root_R=R @ eye, gt_root_R=eye) == pytest.approx(0.0, abs=1e-6)
    # wrong root heading: the same motion now rotated by 0.8 rad about the first root -> large error
    assert W.g_mpjpe(pred, gt, pred_root_R=eye, gt_root_R=eye) > 50.0


def test_glamr_windows_reanchor_every_250_frames():
    gt = walking(300)
    drift = np.zeros((300, 1, 3))
    drift[:, 0, 0] = 0.001 * np.arange(300)  # 1 mm/frame sideways
    # window 0..249: error t mm (anchored at 0) -> mean 124.5; window 250..299: t-250 -> mean 24.5
    expect = (250 * 124.5 + 50 * 24.5) / 300
    assert W.g_mpjpe(gt + drift, gt) == pytest.approx(expect, rel=1e-6)
    # a clip shorter than a window is one window
    assert W.g_mpjpe(gt[:50] + drift[:50], gt[:50]) == pytest.approx(24.5, rel=1e-6)


def test_glamr_first_valid_frame_anchors_the_window():
    gt = walking(20)
    pred = gt.copy()
    pred[0] += np.array([3.0, 0.0, 0.0])  # an undetected first frame with a wild prediction
    valid = np.ones(20, bool)
    valid[0] = False
    assert W.g_mpjpe(pred, gt, valid=valid) == pytest.approx(0.0, abs=1e-9)


def test_g_mpvpe_vertex_error():
    gt_j = walking(40)
    gt_v = gt_j[:, :8] + 0.01
    pred_v = gt_v + np.array([0.0, 0.05, 0.0])
    assert W.g_mpvpe(pred_v, gt_v, gt_j, gt_j) == pytest.approx(50.0)


# --- emdb2 -------------------------------------------------------------------------------------------------------

def offset_after_two(gt: np.ndarray, d: float = 0.1, chunk: int = 100) -> np.ndarray:
    pred = gt.copy()
    later = (np.arange(gt.shape[0]) % chunk) >= 2
    pred[later, :, 0] += d
    return pred


@pytest.mark.parametrize("T, expect", [(100, 98 / 100 * 100), (130, (98 + 28) / 130 * 100),
                                       (50, 48 / 50 * 100), (101, 98 / 100 * 100)])
def test_w_mpjpe_fits_first_two_frames_per_chunk(T, expect):
    gt = walking(T)
    # first two frames of each chunk are exact -> identity fit; 100 mm on every later frame.
    # T=101: the 1-frame last chunk cannot be fitted and is left out.
    assert W.w_mpjpe100(offset_after_two(gt), gt) == pytest.approx(expect, rel=1e-6)


def test_wa_mpjpe_and_w_remove_similarity():
    gt = walking(150)
    R = yaw_matrix(2.0) @ rot_x(0.4)
    pred = 0.5 * gt @ R.T + np.array([10.0, -3.0, 1.0])  # unknown SLAM scale, any rotation
    assert W.wa_mpjpe100(pred, gt) == pytest.approx(0.0, abs=1e-6)
    assert W.w_mpjpe100(pred, gt) == pytest.approx(0.0, abs=1e-6)
    assert W.g_mpjpe(pred, gt) > 100.0  # glamr fits no scale, no pitch


def test_wa_removes_a_constant_offset():
    gt = walking(100)
    assert W.wa_mpjpe100(gt + np.array([0.0, 0.3, 0.0]), gt) == pytest.approx(0.0, abs=1e-6)


def test_w_mpjpe_skips_invalid_frames_for_the_fit():
    gt = walking(100)
    pred = offset_after_two(gt)
    pred[1:3] = gt[1:3]  # frames 1, 2 exact; frame 0 invalid (garbage)
    pred[0] += 4.0
    valid = np.ones(100, bool)
    valid[0] = False
    # fit on frames 1, 2 -> identity; frames 3..99 have 100 mm -> 97 of 99 valid frames
    assert W.w_mpjpe100(pred, gt, valid=valid) == pytest.approx(97 / 99 * 100, rel=1e-6)


def test_umeyama_recovers_known_similarity():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(30, 3))
    R = yaw_matrix(0.3) @ rot_x(-1.2)
    g = 1.7 * p @ R.T + np.array([0.1, 0.2, 0.3])
    sim = umeyama(p, g)
    assert sim.scale == pytest.approx(1.7)
    np.testing.assert_allclose(sim.rotation, R, atol=1e-9)
    assert umeyama(p, g, with_scale=False).scale == 1.0


def test_rte_percent_of_path_length():
    gt = np.zeros((3, J, 3))
    gt[:, :, 0] = np.array([0.0, 0.5, 1.0])[:, None]  # 1 m path
    assert W.rte_percent(gt @ yaw_matrix(1.0).T + 4.0, gt) == pytest.approx(0.0, abs=1e-6)
    # twice as far: rigid fit centres it, errors 0.5, 0, 0.5 m -> mean 1/3 m of a 1 m path = 33.3 %
    assert W.rte_percent(2.0 * gt, gt) == pytest.approx(100.0 / 3.0)
    assert np.isnan(W.rte_percent(np.zeros((3, J, 3)), np.zeros((3, J, 3))))


def test_jitter_of_a_cubic_in_10_m_per_s3():
    t = np.arange(10.0)
    pred = np.zeros((10, J, 3))
    pred[..., 1] = 1e-4 * t[:, None] ** 3  # third difference 6e-4 m; x 30^3 = 16.2 m/s^3 -> 1.62
    assert W.jitter(pred, fps=30.0) == pytest.approx(1.62)
    assert W.jitter(pred, fps=60.0) == pytest.approx(1.62 * 8)


def test_foot_sliding_on_still_ground_truth_feet():
    gt = np.repeat(skeleton(1), 6, axis=0)
    pred = gt.copy()
    pred[:, :, 2] += 0.005 * np.arange(6)[:, None]  # 5 mm/frame while the GT foot is still
    assert W.foot_sliding(pred, gt) == pytest.approx(5.0)
    assert np.isnan(W.foot_sliding(pred, gt + 0.02 * np.arange(6)[:, None, None]))


# --- plausibility ------------------------------------------------------------------------------------------------

def feet_at(height: float, T: int = 5, step: float = 0.0) -> np.ndarray:
    x = skeleton(T)
    for j in (7, 8, 10, 11):
        x[:, j, 1] = height
        x[:, j, 0] = step * np.arange(T)
        x[:, j, 2] = 0.1
    return x


def test_foot_skating_counts_horizontal_motion_on_contacts():
    x = feet_at(0.01, step=0.003)
    x[:, 7, 1] += 0.002 * np.arange(5)  # vertical motion does not count as skating
    assert P.foot_skating(x) == pytest.approx(3.0)
    assert np.isnan(P.foot_skating(feet_at(0.5, step=0.003)))


def test_ground_penetration_mean_depth():
    x = feet_at(0.0)
    x[:, 7, 1] = x[:, 10, 1] = -0.02  # two of four foot points 2 cm under -> 10 mm mean
    assert P.ground_penetration(x) == pytest.approx(10.0)
    assert P.ground_penetration(x, ground_y=-0.5) == pytest.approx(0.0)


def test_bone_length_std():
    x = np.repeat(skeleton(1), 4, axis=0)
    assert P.bone_length_std(x) == pytest.approx(0.0, abs=1e-9)
    head = x[:, 15].copy()
    neck = x[:, 12]
    u = (head - neck) / np.linalg.norm(head - neck, axis=-1, keepdims=True)
    x[:, 15] = neck + u * np.array([0.1, 0.2, 0.1, 0.2])[:, None]  # lengths 0.1/0.2: std 0.05 m on 1 of 21 bones
    assert P.bone_length_std(x) == pytest.approx(50.0 / 21)


def test_reprojection_error_pixels_and_missing_detections():
    T = 3
    pts = np.zeros((T, 17, 3))
    pts[..., 2] = 2.0
    pts[:, 1, 2] = -1.0  # behind the camera: ignored
    R = np.repeat(np.eye(3)[None], T, 0)
    t = np.zeros((T, 3))
    K = np.tile([1000.0, 1000.0, 960.0, 540.0], (T, 1))
    kp = np.zeros((T, 17, 3))
    kp[..., 0], kp[..., 1], kp[..., 2] = 963.0, 544.0, 1.0  # 3-4-5 triangle: 5 px
    kp[0, :, :2] = np.nan
    kp[0, :, 2] = 0.0  # a frame without detections
    kp[1, 5] = (0.0, 0.0, 0.1)  # low confidence: ignored
    assert P.reprojection_error(pts, R, t, K, kp) == pytest.approx(5.0)
    kp[..., 2] = 0.0
    with pytest.raises(EvalInputError, match="no keypoint"):
        P.reprojection_error(pts, R, t, K, kp)

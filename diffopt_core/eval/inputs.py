"""Measured quality of a scenario's generated inputs, to check the presets against what real front-ends do.

Figures (all from the bundle against the truth): the initial articulation's camera-frame MPJPE and PA-MPJPE (mm,
FK of the bundle's rotations on the bundle's noisy shape), the 2D error in px per 1000 px of person height
(median and mean over detected points, and the share of gross errors over 100 px/1000 px), the detection rate,
the SLAM scale (similarity fit of SLAM camera centres onto the true ones) and drift (the largest camera-centre
error after that fit, in % of the camera's path), and the ground-truth residuals.
"""

from __future__ import annotations

import numpy as np
import torch

from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.eval.alignment import umeyama
from diffopt_core.eval.camera_path import path_length
from diffopt_core.eval.metrics import mpjpe, pa_mpjpe
from diffopt_core.eval.scenario import Scenario

FIGURES = ("init_mpjpe_mm", "init_pa_mpjpe_mm", "kp2d_median_px_per_1000", "kp2d_mean_px_per_1000",
           "kp2d_gross_pct", "detected_pct", "slam_scale", "slam_drift_pct", "camera_path_m", "person_path_m",
           "person_height_px", "bone_residual_mm", "fk_residual_mm")


def camera_frame_joints(local_rotmats: np.ndarray, rest_joints: np.ndarray, body: CanonicalBody) -> np.ndarray:
    """FK of rotations whose [:, 0] is R_cam_from_pelvis, pelvis at the origin: (T, 22, 3) in camera axes."""
    with torch.no_grad():
        R = torch.from_numpy(local_rotmats)
        j, _ = body.forward_kinematics(R, torch.zeros(R.shape[0], 3, dtype=R.dtype), torch.from_numpy(rest_joints))
    return j.numpy()


def true_camera_frame_joints(scn: Scenario) -> np.ndarray:
    """Ground-truth joints rotated into the true camera (pelvis-relative translation is irrelevant to MPJPE)."""
    return np.einsum("tij,tnj->tni", scn.camera.R, scn.truth.joints_world) + scn.camera.t[:, None]


def slam_centres(cam_R: np.ndarray, cam_t: np.ndarray) -> np.ndarray:
    """Camera centres -R^T t in the camera's world."""
    return -np.einsum("tji,tj->ti", cam_R, cam_t)


def measure_inputs(scn: Scenario, body: CanonicalBody | None = None) -> dict[str, float]:
    """The FIGURES of one scenario."""
    body = body or load_body()
    b, truth = scn.bundle, scn.truth
    with torch.no_grad():
        rest_noisy = body.rest_joints(torch.from_numpy(np.asarray(b.body_shape))).numpy()
    pred = camera_frame_joints(b.init_local_rotmats, rest_noisy, body)
    gt = true_camera_frame_joints(scn)
    det = b.keypoints[..., 2] > 0
    err = np.linalg.norm(b.keypoints[..., :2] - scn.keypoints_true, axis=-1)
    err_norm = (err / (scn.person_px[:, None] / 1000.0))[det]
    true_c, slam_c = scn.camera.centres, slam_centres(b.cam_R, b.cam_t)
    sim = umeyama(slam_c, true_c, with_scale=True)
    cam_len = path_length(true_c)
    drift = np.linalg.norm(sim.apply(slam_c) - true_c, axis=-1).max()
    return {
        "init_mpjpe_mm": mpjpe(pred, gt),
        "init_pa_mpjpe_mm": pa_mpjpe(pred, gt),
        "kp2d_median_px_per_1000": float(np.median(err_norm)),
        "kp2d_mean_px_per_1000": float(err_norm.mean()),
        "kp2d_gross_pct": float((err_norm > 100).mean() * 100),
        "detected_pct": float(det.mean() * 100),
        "slam_scale": 1.0 / sim.scale,
        "slam_drift_pct": float(drift / cam_len * 100) if cam_len > 0.05 else float("nan"),
        "camera_path_m": cam_len,
        "person_path_m": path_length(truth.joints_world[:, 0]),
        "person_height_px": float(np.median(scn.person_px)),
        "bone_residual_mm": truth.bone_residual_mm,
        "fk_residual_mm": truth.fk_residual_mm,
    }

"""Front-end corruptions: a 2D detector's keypoints, a per-frame regressor's articulation, 3D landmarks.

Keypoints: (T, 17, 3) COCO-17 x, y in pixels (origin top-left, y down) and confidence; undetected points have
confidence 0 and NaN coordinates. Rotations: (T, 22, 3, 3) canonical local rotations, [:, 0] the camera-frame
root `R_cam_from_pelvis`. Angles in configs are degrees. Randomness comes only from the generator passed in.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from diffopt_core.body.canonical import COCO17_NAMES, JOINT_INDEX
from diffopt_core.eval.noise import event_spans, lowpass_noise
from diffopt_core.eval.scenario_config import KeypointNoiseConfig, LandmarkNoiseConfig, PoseNoiseConfig

_COCO = {n: i for i, n in enumerate(COCO17_NAMES)}
COCO_MIRROR = tuple(
    _COCO[n.replace("left_", "right_")] if n.startswith("left_")
    else _COCO[n.replace("right_", "left_")] if n.startswith("right_") else i
    for i, n in enumerate(COCO17_NAMES))
OCCLUSION_GROUPS: tuple[tuple[int, ...], ...] = tuple(
    tuple(_COCO[n] for n in names) for names in (
        ("left_shoulder", "left_elbow", "left_wrist"), ("right_shoulder", "right_elbow", "right_wrist"),
        ("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"),
        ("left_knee", "left_ankle"), ("right_knee", "right_ankle"),
        ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")))


def corrupt_keypoints(uv: np.ndarray, depth: np.ndarray, person_px: np.ndarray, image_size: tuple[int, int],
                      fps: float, cfg: KeypointNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Detector-like keypoints from true projections.

    uv: (T, 17, 2) true pixel positions; depth: (T, 17) camera-frame z; person_px: (T,) person height in pixels.
    Returns (T, 17, 3). Points behind the camera or outside the image are undetected.
    """
    T, K = uv.shape[:2]
    unit = (person_px / 1000.0)[:, None, None]
    xy = uv + cfg.sigma_px_per_1000 * unit * rng.standard_normal((T, K, 2))
    conf = np.clip(rng.normal(cfg.confidence_mean, 0.08, (T, K)), 0.35, 1.0)
    outlier = rng.random((T, K)) < cfg.outlier_rate
    angle = rng.uniform(0, 2 * np.pi, (T, K))
    radius = np.abs(rng.standard_normal((T, K))) * cfg.outlier_px_per_1000 * unit[..., 0]
    xy[outlier] += np.stack((np.cos(angle), np.sin(angle)), -1)[outlier] * radius[outlier][:, None]
    conf[outlier] = rng.uniform(0.3, 0.8, outlier.sum())
    for s, e in event_spans(rng, T, cfg.swap_rate, cfg.swap_mean_frames):
        xy[s:e] = xy[s:e][:, COCO_MIRROR]
        conf[s:e] = conf[s:e][:, COCO_MIRROR]
    missing = np.zeros((T, K), dtype=bool)
    for s, e in event_spans(rng, T, cfg.occlusion_rate, cfg.occlusion_mean_s * fps):
        missing[s:e, list(OCCLUSION_GROUPS[rng.integers(len(OCCLUSION_GROUPS))])] = True
    missing |= (rng.random(T) < cfg.frame_dropout_rate)[:, None]
    W, H = image_size
    outside = (depth <= 0.05) | (uv[..., 0] < 0) | (uv[..., 0] >= W) | (uv[..., 1] < 0) | (uv[..., 1] >= H)
    missing |= outside
    xy[missing] = np.nan
    conf[missing] = 0.0
    return np.concatenate((xy, conf[..., None]), axis=-1)


def _angular_noise(rng: np.random.Generator, T: int, n: int, fps: float, white_deg: float, bias_deg: float,
                   slow_deg: float, slow_time_s: float) -> np.ndarray:
    """(T, n, 3) axis-angle noise: per-clip bias + slow correlated + per-frame white, radians."""
    bias = np.deg2rad(bias_deg) * rng.standard_normal((1, n, 3))
    white = np.deg2rad(white_deg) * rng.standard_normal((T, n, 3))
    slow = lowpass_noise(rng, (T, n, 3), slow_time_s * fps)
    return bias + white + np.deg2rad(slow_deg) * slow


def corrupt_pose(local_rotmats: np.ndarray, R_cam_from_world: np.ndarray, fps: float, cfg: PoseNoiseConfig,
                 rng: np.random.Generator) -> np.ndarray:
    """Regressor-like initial articulation: (T, 22, 3, 3) world-root local rotations + true camera -> init rotations
    whose [:, 0] is a noisy `R_cam_from_pelvis`, with occasional front/back flips about the camera's vertical axis."""
    T, J = local_rotmats.shape[:2]
    out = local_rotmats.copy()
    n_j = _angular_noise(rng, T, J - 1, fps, cfg.joint_sigma_deg, cfg.joint_bias_deg, cfg.joint_slow_deg,
                         cfg.slow_time_s)
    out[:, 1:] = local_rotmats[:, 1:] @ Rotation.from_rotvec(n_j.reshape(-1, 3)).as_matrix().reshape(T, J - 1, 3, 3)
    root_cam = R_cam_from_world @ local_rotmats[:, 0]
    n_r = _angular_noise(rng, T, 1, fps, cfg.root_sigma_deg, cfg.root_bias_deg, cfg.root_slow_deg,
                         cfg.slow_time_s)[:, 0]
    root_cam = Rotation.from_rotvec(n_r).as_matrix() @ root_cam
    flip = Rotation.from_rotvec([0.0, np.pi, 0.0]).as_matrix()
    for s, e in event_spans(rng, T, cfg.flip_rate, cfg.flip_mean_frames):
        root_cam[s:e] = flip @ root_cam[s:e]
    out[:, 0] = root_cam
    return out


def corrupt_shape(shape: np.ndarray, cfg: PoseNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """The regressor's body shape: the true coefficients plus Gaussian noise."""
    return shape + cfg.shape_sigma * rng.standard_normal(shape.shape)


LANDMARK_GROUPS: tuple[tuple[str, ...], ...] = (
    ("left_shoulder", "left_elbow", "left_wrist"), ("right_shoulder", "right_elbow", "right_wrist"),
    ("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"), ("left_knee", "left_ankle"),
    ("right_knee", "right_ankle"), ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"))
"""Canonical joints hidden together by one occlusion (as `OCCLUSION_GROUPS` for the 2D keypoints)."""


def corrupt_landmarks(joints: np.ndarray, true_height_m: float, fps: float, cfg: LandmarkNoiseConfig,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Regressor-like metric 3D landmarks from true joints: (T, 22, 3) metres -> noisy (T, 22, 3), visibility (T, 22).

    One overall scale per clip (log-normal, pulled towards the typical height), per-joint bias + slow + white
    noise, gross outliers with middling visibility, occluded parts with low visibility."""
    T, J = joints.shape[:2]
    scale = np.exp(cfg.scale_sigma * rng.standard_normal()) * (cfg.typical_height_m / true_height_m) ** cfg.scale_shrink
    centre = joints[:, :1]
    out = centre + scale * (joints - centre)
    out = out + cfg.bias_m * rng.standard_normal((1, J, 3)) + cfg.sigma_m * rng.standard_normal((T, J, 3))
    out = out + cfg.slow_m * lowpass_noise(rng, (T, J, 3), cfg.slow_time_s * fps)
    vis = np.clip(rng.normal(0.92, 0.06, (T, J)), 0.35, 1.0)
    outlier = rng.random((T, J)) < cfg.outlier_rate
    direction = rng.standard_normal((T, J, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    radius = np.abs(rng.standard_normal((T, J))) * cfg.outlier_m
    out[outlier] += direction[outlier] * radius[outlier][:, None]
    vis[outlier] = rng.uniform(0.3, 0.95, outlier.sum())
    for s, e in event_spans(rng, T, cfg.occlusion_rate, cfg.occlusion_mean_s * fps):
        group = LANDMARK_GROUPS[rng.integers(len(LANDMARK_GROUPS))]
        vis[s:e, [JOINT_INDEX[n] for n in group]] = rng.uniform(0.0, 0.5)
    return out, vis

"""The virtual operator's camera and its SLAM estimate.

World: right-handed, +Y up, metres (the mocap clip's world). Camera: OpenCV pinhole, +Z forward, +Y down,
`x_cam = R_cam_from_world @ x_world + t`. Randomness comes only from the `np.random.Generator` passed in.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from diffopt_core.eval.alignment import yaw_matrix
from diffopt_core.eval.noise import bandlimited_noise
from diffopt_core.eval.scenario_config import CameraConfig, SlamConfig

UP = np.array([0.0, 1.0, 0.0])


def first_order_lag(x: np.ndarray, fps: float, tau_s: float) -> np.ndarray:
    """Causal exponential follow of (T, D) targets with time constant `tau_s`, starting on the first target."""
    alpha = 1.0 - np.exp(-1.0 / (fps * max(tau_s, 1e-6)))
    y = np.empty_like(x)
    y[0] = x[0]
    for t in range(1, x.shape[0]):
        y[t] = y[t - 1] + alpha * (x[t] - y[t - 1])
    return y


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(T, 3) camera centres and aim points -> (T, 3, 3) R_cam_from_world with no roll (image +Y is world down)."""
    z = target - eye
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(-UP, z)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack((x, y, z), axis=-2)


def operator_camera(pelvis: np.ndarray, heading0: float, fps: float, cfg: CameraConfig,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True camera for a person whose (T, 3) pelvis path is given: (R_cam_from_world, t, centres), each per frame.

    The operator stands `distance_m` from the person in the direction `azimuth_deg` off their first-frame heading,
    follows their horizontal position with a first-order lag, aims at the lagged pelvis, walks with a vertical bob
    when moving, and shakes (band-limited) in position and rotation.
    """
    T = pelvis.shape[0]
    ground = pelvis * np.array([1.0, 0.0, 1.0])
    fwd = np.array([np.sin(heading0), 0.0, np.cos(heading0)])
    offset = yaw_matrix(np.deg2rad(cfg.azimuth_deg)) @ fwd * cfg.distance_m + UP * cfg.height_m
    centre = first_order_lag(ground, fps, cfg.follow_lag_s) + offset
    speed = np.linalg.norm(np.gradient(centre, axis=0), axis=-1) * fps if T > 1 else np.zeros(T)
    phase = 2 * np.pi * cfg.bob_hz * np.arange(T) / fps + rng.uniform(0, 2 * np.pi)
    centre[:, 1] += cfg.bob_m * np.minimum(speed, 1.0) * np.sin(phase)
    centre += cfg.shake_pos_m * bandlimited_noise(rng, (T, 3), fps, cfg.shake_hz)
    aim = first_order_lag(pelvis, fps, cfg.aim_lag_s)
    R = look_at(centre, aim)
    shake = np.deg2rad(cfg.shake_rot_deg) * bandlimited_noise(rng, (T, 3), fps, cfg.shake_hz)
    R = Rotation.from_rotvec(shake).as_matrix() @ R
    t = -np.einsum("tij,tj->ti", R, centre)
    return R, t, centre


def path_length(points: np.ndarray) -> float:
    """Total length of a (T, 3) polyline, metres."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=-1).sum()) if len(points) > 1 else 0.0


def slam_camera(R_true: np.ndarray, centre_true: np.ndarray, fps: float, cfg: SlamConfig,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """The SLAM estimate of a true camera: (R_cam_from_world, t) in the SLAM world, and the scale used.

    SLAM world: the first camera's frame (`gravity_aligned=False`) or a +Y-up world with a random yaw about the
    first camera centre. Centres are scaled by the unknown scale, and drift grows with the distance travelled:
    |drift(t)| ~ drift_fraction * path_length(0..t), along a smoothly varying direction. The rotation drifts about a
    smooth random axis at `rot_drift_deg_per_s`.
    """
    T = R_true.shape[0]
    lo, hi = cfg.scale_range
    scale = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    if cfg.gravity_aligned:
        R_slam_from_world = yaw_matrix(rng.uniform(-np.pi, np.pi))
    else:
        R_slam_from_world = R_true[0]
    steps = np.r_[0.0, np.linalg.norm(np.diff(centre_true, axis=0), axis=-1)]
    travelled = np.cumsum(steps)
    direction = bandlimited_noise(rng, (T, 3), fps, cfg.drift_hz) / np.sqrt(3.0)
    drift = cfg.drift_fraction * travelled[:, None] * direction
    centre = scale * ((centre_true - centre_true[0]) @ R_slam_from_world.T + drift)
    rate = np.deg2rad(cfg.rot_drift_deg_per_s) / fps
    axis = bandlimited_noise(rng, (T, 3), fps, 0.05)
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    steps_rot = rate * axis
    steps_rot[0] = 0.0
    rot_drift = Rotation.from_rotvec(np.cumsum(steps_rot, axis=0)).as_matrix()
    R = R_true @ R_slam_from_world.T @ rot_drift
    t = -np.einsum("tij,tj->ti", R, centre)
    return R, t, scale

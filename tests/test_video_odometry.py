"""Visual odometry on synthetic sequences with known camera motion: a real frame warped by H = K R K^-1."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import SHARED_DATA as DATA
from diffopt_core.geometry.arrays import kabsch_rotations
from diffopt_core.video.odometry import OdometryConfig, VisualOdometry
from diffopt_core.video.track import default_intrinsics

W, H = 480, 270


@pytest.fixture(scope="module")
def scene() -> np.ndarray:
    cap = cv2.VideoCapture(str(DATA / "videos" / "juggle_static.mp4"))
    ok, frame = cap.read()
    cap.release()
    assert ok
    return frame  # 1280 x 720, larger than the synthetic camera so warps stay inside it


def _K() -> np.ndarray:
    fx, fy, cx, cy = default_intrinsics((W, H), 60.0)
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def _render(scene: np.ndarray, R_cam_from_world: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The view of a camera turned by R from the first one: pixel x1 = K R K^-1 x0 (scene pixels shifted)."""
    K_scene = K.copy()
    K_scene[0, 2] += (scene.shape[1] - W) / 2
    K_scene[1, 2] += (scene.shape[0] - H) / 2
    M = K_scene @ R_cam_from_world.T @ np.linalg.inv(K)  # output pixel -> scene pixel
    return cv2.warpPerspective(scene, M, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def _angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.degrees(np.linalg.norm(Rotation.from_matrix(np.swapaxes(A, -1, -2) @ B).as_rotvec(), axis=-1))


def test_kabsch_recovers_rotation() -> None:
    rng = np.random.default_rng(1)
    R = Rotation.random(4, random_state=2).as_matrix()
    src = rng.normal(size=(4, 20, 3))
    dst = np.einsum("bij,bnj->bni", R, src)
    assert np.allclose(kabsch_rotations(src, dst), R, atol=1e-9)


def test_rotation_sequence_recovered(scene: np.ndarray) -> None:
    K = _K()
    T = 40
    i = np.arange(T)
    # A pan of 0.3 deg/frame (12 deg in all) with a slow tilt and a little roll.
    angles = np.stack((0.3 * i, 2.0 * np.sin(i / 12.0), 0.03 * i), axis=1)
    truth = Rotation.from_euler("yxz", angles, degrees=True).as_matrix()
    vo = VisualOdometry(K, 1.0)
    # The "person" box hides a patch that moves on its own; the odometry must ignore it.
    patch = scene[100:200, 100:180].copy()
    for t in range(T):
        img = _render(scene, truth[t], K)
        x0 = 200 + 3 * t
        img[100:200, x0:x0 + 80] = patch
        vo.step(img, np.array([x0, 100, x0 + 80, 200], dtype=float))
    track = vo.finish()
    err = _angle_deg(track.R_cam_from_world, truth)
    print(f"synthetic pan: rotation error mean {err.mean():.4f} deg, max {err.max():.4f} deg, "
          f"true total {_angle_deg(truth[:1], truth[-1:])[0]:.2f} deg, keyframes {track.num_keyframes}")
    assert not track.static
    assert err.max() < 0.1
    assert track.max_rotation_deg == pytest.approx(_angle_deg(np.eye(3)[None], truth).max(), abs=0.1)
    assert not track.translating.any()  # pure rotation: no essential-matrix frame
    assert np.abs(track.t_cam_from_world).max() == 0.0


def test_static_camera_is_identity(scene: np.ndarray) -> None:
    K = _K()
    rng = np.random.default_rng(0)
    base = _render(scene, np.eye(3), K)
    vo = VisualOdometry(K, 1.0, OdometryConfig())
    for _ in range(12):
        noisy = np.clip(base.astype(np.int16) + rng.integers(-3, 4, base.shape), 0, 255).astype(np.uint8)
        vo.step(noisy, None)
    track = vo.finish()
    assert track.static and track.motion == "static"
    assert track.max_rotation_deg < 0.05
    assert np.allclose(track.R_cam_from_world, np.eye(3)) and not track.t_cam_from_world.any()


@pytest.mark.parametrize(("total_deg", "motion"), [(1.5, "near-static"), (3.0, "moving")])
def test_small_rotation_is_not_static(scene: np.ndarray, total_deg: float, motion: str) -> None:
    K = _K()
    truth = Rotation.from_euler("y", np.linspace(0, total_deg, 12)[:, None], degrees=True).as_matrix()
    vo = VisualOdometry(K, 1.0)
    for R in truth:
        vo.step(_render(scene, R, K), None)
    track = vo.finish()
    assert not track.static and track.motion == motion
    assert track.max_rotation_deg == pytest.approx(total_deg, abs=0.05)
    assert _angle_deg(track.R_cam_from_world, truth).max() < 0.05  # the estimate is kept


def test_downscaled_frames_use_scaled_intrinsics(scene: np.ndarray) -> None:
    # The odometry gets full-resolution K and frames at half size (scale 2): rotations must not change.
    K = _K()
    truth = Rotation.from_euler("x", np.linspace(0, 3.0, 10)[:, None], degrees=True).as_matrix()
    K_full = K.copy()
    K_full[:2] *= 2.0
    vo = VisualOdometry(K_full, 2.0)
    for R in truth:
        vo.step(_render(scene, R, K), None)
    assert _angle_deg(vo.finish().R_cam_from_world, truth).max() < 0.1


def test_translation_trust_follows_the_essential_matrix_frames_and_the_tracks() -> None:
    from diffopt_core.video.odometry import CameraTrack

    T = 10  # shorter than the trust window: every frame sees the whole clip
    translating = np.array([True] * 5 + [False] * 5)
    track = CameraTrack(np.tile(np.eye(3), (T, 1, 1)), np.zeros((T, 3)), False, 5.0, np.zeros(T), np.zeros(T),
                        np.full(T, 80), translating, 1, "moving")
    assert track.translation_trust(fps=30.0).tolist() == [0.5] * T
    long = np.array([True] * 60 + [False] * 60)
    track = CameraTrack(np.tile(np.eye(3), (120, 1, 1)), np.zeros((120, 3)), False, 5.0, np.zeros(120),
                        np.zeros(120), np.r_[np.full(100, 80), np.full(20, 20)], long, 1, "moving")
    trust = track.translation_trust(fps=30.0)
    assert trust[:40].min() == 1.0 and trust[80:].max() == 0.0 and 0.0 < trust[60] < 1.0
    assert dataclasses.replace(track, motion="near-static").translation_trust(fps=30.0).min() == 1.0  # zero is right

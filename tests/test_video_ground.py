"""The floor gives monocular odometry its metric scale (`video.ground`): synthetic views with known geometry."""

from __future__ import annotations

import numpy as np

from diffopt_core.video.ground import GroundConfig, fit_ground_plane, frame_scale, metric_camera_path

K = np.array([[500.0, 0, 320], [0, 500.0, 180], [0, 0, 1]])
CAMERA_HEIGHT_M = 1.6  # the floor is y = +1.6 in the first camera (OpenCV: y down)


def _project(X: np.ndarray) -> np.ndarray:
    p = X @ K.T
    return p[:, :2] / p[:, 2:3]


def _scene(rng: np.random.Generator) -> np.ndarray:
    floor = np.c_[rng.uniform(-4, 4, 300), np.full(300, CAMERA_HEIGHT_M), rng.uniform(2.5, 20, 300)]
    trees = np.c_[rng.choice([-3.5, 3.5], 150), rng.uniform(-6, 1.5, 150), rng.uniform(3, 20, 150)]
    return np.concatenate((floor, trees))


def _second_view(X: np.ndarray, forward_m: float, yaw_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    centre = np.array([0.1, 0.0, forward_m])
    t = -R @ centre
    return R, t, X @ R.T + t


def test_the_floor_plane_gives_the_metric_length_of_a_unit_translation() -> None:
    rng = np.random.default_rng(0)
    X0 = _scene(rng)
    R, t, X1 = _second_view(X0, 0.4, 1.5)
    keep = (X1[:, 2] > 0.5) & (X0[:, 2] > 0.5)
    p0 = _project(X0[keep]) + rng.normal(0, 0.3, (keep.sum(), 2))
    p1 = _project(X1[keep]) + rng.normal(0, 0.3, (keep.sum(), 2))
    inside = (p1[:, 0] > 0) & (p1[:, 0] < 640) & (p1[:, 1] > 0) & (p1[:, 1] < 360)
    units_per_metre = 1 / 7.0  # the odometry's translation is in some unknown unit
    m = fit_ground_plane(p0[inside], p1[inside], K, R, t * units_per_metre, 360, GroundConfig(),
                         np.random.default_rng(1))
    assert m is not None
    h_units = 1 / np.linalg.norm(m)
    assert abs(h_units / units_per_metre - CAMERA_HEIGHT_M) < 0.05 * CAMERA_HEIGHT_M
    assert np.degrees(np.arccos(m[1] * h_units)) < 3  # the normal is the camera's down axis
    # The person's soles, 6 m ahead on the floor in the second camera, give metres per unit.
    soles = np.array([[0.2, 0.0, 6.0], [0.4, 0.0, 6.1]]) + [0, CAMERA_HEIGHT_M, 0]
    assert abs(frame_scale(m, R, t * units_per_metre, soles) * units_per_metre - 1) < 0.05


def test_no_floor_no_plane() -> None:
    """A camera walking down a corridor whose floor has no texture sees only walls low in the image: no scale."""
    rng = np.random.default_rng(2)
    X0 = np.c_[rng.choice([-1.5, 1.5], 300), rng.uniform(-2, 1.5, 300), rng.uniform(2, 6, 300)]
    R, t, X1 = _second_view(X0, 0.3, 0.0)
    p0, p1 = _project(X0), _project(X1)
    assert fit_ground_plane(p0, p1, K, R, t, 360, GroundConfig(), rng) is None


def test_the_metric_path_chains_keyframes_with_their_own_units() -> None:
    """Each keyframe segment's translations come in their own unit; the floor's per-frame scale undoes it."""
    T = 10
    truth = np.c_[np.zeros(T), np.zeros(T), 0.05 * np.arange(T) ** 1.2]  # metric camera centres
    keyframe = np.array([0, 0, 0, 0, 3, 3, 3, 6, 6, 6])
    unit_m = {0: 2.0, 3: 5.0, 6: 0.5}  # metres per unit of each segment
    R = np.tile(np.eye(3), (T, 1, 1))
    C_units = np.zeros((T, 3))
    for i in range(1, T):
        k = keyframe[i]
        C_units[i] = C_units[k] + (truth[i] - truth[k]) / unit_m[k]
    t = -C_units
    scale = np.array([np.nan] + [unit_m[k] for k in keyframe[1:]])
    scale[5] = np.nan  # unmeasured: takes its segment's median
    found = metric_camera_path(R, t, keyframe, scale)
    assert found is not None
    t_m, info = found
    np.testing.assert_allclose(-t_m, truth, atol=1e-12)
    assert info["frames_measured"] == 8
    assert metric_camera_path(R, t, keyframe, np.full(T, np.nan)) is None

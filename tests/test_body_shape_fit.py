"""Shape from bone lengths (`body.shape_fit`) and the video front-end's subject estimate (`video.subject`): a known
body's lengths are recovered through outliers, a stated height is kept, unconfident landmarks are ignored."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from diffopt_core.body.canonical import JOINT_INDEX
from diffopt_core.body.model import load_body
from diffopt_core.body.shape_fit import (LANDMARK_BONES, SKELETON_BONES, ShapeFitConfig, fit_shape,
                                         rest_bone_lengths, shape_at_height)
from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import check_height
from diffopt_core.video.keypoints import MP_INDEX, NUM_LANDMARKS
from diffopt_core.video.skeleton import DIRECT_LANDMARKS
from diffopt_core.video.subject import SubjectConfig, estimate_subject

TRUE_SHAPE = np.array([0.5, -0.3, 0.2, 0.0, 0.1, -0.2, 0.0, 0.1, 0.0, 0.0])


def test_plain_fit_matches_the_ground_truth_fit_of_before() -> None:
    """The defaults are the benchmark's ground-truth fit: damped Gauss-Newton, ridge 1e-4, no robust loss."""
    body = load_body()
    found = fit_shape(rest_bone_lengths(body, TRUE_SHAPE), body)
    assert found.rms_mm < 1.0 and found.scale == 1.0
    assert np.abs(found.lengths_m - rest_bone_lengths(body, TRUE_SHAPE)).max() < 0.002


def test_robust_fit_recovers_a_known_shape_through_outlier_bones() -> None:
    body = load_body()
    truth = rest_bone_lengths(body, TRUE_SHAPE)
    target = truth.copy()
    bad = [3, 11, 17]  # spine1, right foot, right elbow: 8, 6 and 10 cm off
    target[bad] += [0.08, -0.06, 0.10]
    good = np.setdiff1d(np.arange(len(truth)), bad)
    robust = fit_shape(target, body, config=ShapeFitConfig(robust_scale=0.005, bound=3.0))
    plain = fit_shape(target, body)
    assert np.abs(robust.lengths_m - truth)[good].max() < 0.001
    assert abs(robust.height_m - body.height(TRUE_SHAPE)) < 0.005  # the crown is above the last joint
    assert np.abs(robust.residual_m[bad]).min() > 0.05  # the outliers are left as residuals, not fitted
    assert np.abs(plain.lengths_m - truth)[good].max() > 0.005  # least squares is dragged by them


def test_bounds_hold_and_a_stated_height_keeps_the_proportions() -> None:
    body = load_body()
    giant = fit_shape(rest_bone_lengths(body, TRUE_SHAPE) * 2.0, body, config=ShapeFitConfig(bound=1.5))
    assert np.abs(giant.shape).max() <= 1.5 + 1e-12
    shape = shape_at_height(body, TRUE_SHAPE, 1.60)
    assert abs(body.height(shape) - 1.60) < 0.002
    ratio = rest_bone_lengths(body, shape) / rest_bone_lengths(body, TRUE_SHAPE)
    assert np.abs(ratio / np.median(ratio) - 1.0).max() < 0.05  # the shape space holds no pure scaling


def _landmarks(shape: np.ndarray, T: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe-like world landmarks of a body with `shape`, turned at random each frame, hip-centred, with 3 mm
    noise; landmarks that are not taken as joints are NaN; visibility 0.9."""
    body = load_body()
    rest = body.rest_joints(shape).numpy()
    R = Rotation.random(T, random_state=1).as_matrix()
    world = np.full((T, NUM_LANDMARKS, 3), np.nan)
    for j, m in DIRECT_LANDMARKS.items():
        world[:, MP_INDEX[m]] = rest[JOINT_INDEX[j]] @ R.transpose(0, 2, 1)
    world += 0.003 * rng.standard_normal(world.shape)
    world -= 0.5 * (world[:, MP_INDEX["left_hip"]] + world[:, MP_INDEX["right_hip"]])[:, None]
    return world, np.full((T, NUM_LANDMARKS), 0.9)


def test_subject_from_landmarks_ignores_unconfident_frames_and_outliers() -> None:
    body = load_body()
    rng = np.random.default_rng(0)
    world, vis = _landmarks(TRUE_SHAPE, 60, rng)
    wrist, knee = MP_INDEX["left_wrist"], MP_INDEX["right_knee"]
    world[:25, wrist] += 0.4  # a wrist lost for 25 frames, reported with low visibility: not counted
    vis[:25, wrist] = 0.4
    world[40:46, knee] += 0.3  # a knee wrong in 6 confident frames: outvoted by the median
    world[50:] = np.nan  # nobody in the last frames
    vis[50:] = 0.0
    est = estimate_subject(world, vis, body, SubjectConfig())
    truth = rest_bone_lengths(body, TRUE_SHAPE, LANDMARK_BONES)
    assert np.abs(est.shape).max() > 0.1  # not the mean shape
    assert np.abs(rest_bone_lengths(body, est.shape, LANDMARK_BONES) - truth).max() < 0.008
    assert abs(est.height_m - body.height(TRUE_SHAPE)) < 0.03 and est.height_source == "landmarks"
    assert est.bones["left_forearm"]["frames"] == 25 and est.bones["right_thigh"]["frames"] == 50
    stated = estimate_subject(world, vis, body, SubjectConfig(), height_m=1.62)
    assert abs(stated.height_m - 1.62) < 0.003 and stated.height_source == "stated"
    typical = estimate_subject(world, vis, body, SubjectConfig(scale="proportions"))
    assert abs(typical.height_m - 1.70) < 0.003 and typical.height_source == "typical"
    nobody = estimate_subject(world[50:], vis[50:], body)
    assert np.allclose(nobody.shape, 0.0, atol=1e-6) and nobody.height_source == "mean"


@pytest.mark.parametrize("height", [0.49, 2.51, float("nan")])
def test_a_height_outside_the_range_is_refused(height: float) -> None:
    with pytest.raises(ConfigError, match="height"):
        check_height(height)
    world, vis = _landmarks(TRUE_SHAPE, 10, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="height"):
        estimate_subject(world, vis, load_body(), height_m=height)


def test_a_stated_height_reaches_a_bundle_with_or_without_a_shape(tmp_path) -> None:
    from conftest import bundle_bytes
    from diffopt_core.io.bundle import load_bundle
    from diffopt_core.pipeline import subject_summary, with_height

    body = load_body()
    (tmp_path / "plain.npz").write_bytes(bundle_bytes())
    (tmp_path / "shaped.npz").write_bytes(bundle_bytes(body_shape=TRUE_SHAPE))
    plain = with_height(load_bundle(tmp_path / "plain.npz"), 1.6, body)
    assert plain.body_shape is None and plain.height_m == 1.6  # the fit scales the mean body to it
    assert subject_summary(plain, body)["height_m"] == 1.6
    shaped = with_height(load_bundle(tmp_path / "shaped.npz"), 1.6, body)
    assert abs(body.height(shaped.body_shape) - 1.6) < 0.002  # the shape is what the fit uses: refitted
    summary = subject_summary(shaped, body)
    assert summary["source"] == "bundle" and abs(summary["height_m"] - 1.6) < 0.002

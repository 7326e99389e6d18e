"""Bundle validation: every rejection named in docs/bundle.md, each with its message."""

from __future__ import annotations

import numpy as np
import pytest

from diffopt_core.errors import BundleError
from diffopt_core.io.bundle import load_bundle, save_bundle, validate_bundle_arrays

T = 5


def good() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    kp = np.concatenate((rng.uniform(100, 500, (T, 17, 2)), np.ones((T, 17, 1))), -1)
    return {
        "format_version": np.int64(1), "fps": np.float64(30.0), "image_size": np.array([640, 480]),
        "keypoints": kp, "init_local_rotmats": np.tile(np.eye(3), (T, 22, 1, 1)),
        "cam_R": np.tile(np.eye(3), (T, 1, 1)), "cam_t": np.zeros((T, 3)),
        "cam_intrinsics": np.tile([600.0, 600.0, 320.0, 240.0], (T, 1)),
    }


def problems_of(arrays: dict) -> str:
    with pytest.raises(BundleError) as info:
        validate_bundle_arrays(arrays, source="b.npz")
    return str(info.value)


def test_good_bundle_round_trips(tmp_path):
    path = tmp_path / "b.npz"
    b = validate_bundle_arrays(good())
    save_bundle(b, path)
    b2 = load_bundle(path)
    assert b2.num_frames == T and b2.fps == 30.0 and b2.image_size == (640, 480)
    np.testing.assert_allclose(b2.keypoints, b.keypoints)


@pytest.mark.parametrize("key", ["fps", "image_size", "keypoints", "cam_R", "cam_t", "cam_intrinsics"])
def test_missing_key(key):
    a = good()
    del a[key]
    assert f"missing key '{key}'" in problems_of(a)


def test_missing_initial_pose():
    a = good()
    del a["init_local_rotmats"]
    assert "need 'init_local_rotmats'" in problems_of(a)


def test_wrong_shape():
    a = good()
    a["keypoints"] = a["keypoints"][:, :15]
    assert "'keypoints' has shape (5, 15, 3), expected (T, 17, 3)" in problems_of(a)


def test_nan_in_camera():
    a = good()
    a["cam_t"][2, 1] = np.nan
    assert "'cam_t' contains NaN or Inf" in problems_of(a)


def test_nan_in_detected_keypoint_but_not_in_undetected():
    a = good()
    a["keypoints"][1, 3] = [np.nan, np.nan, 0.0]  # undetected: allowed
    validate_bundle_arrays(a)
    a["keypoints"][1, 4] = [np.inf, 3.0, 0.9]
    assert "NaN/Inf coordinates on detected keypoints" in problems_of(a)


def test_non_rotation_matrices():
    a = good()
    a["cam_R"][3] = np.diag([1.0, 1.0, -1.0])
    msg = problems_of(a)
    assert "'cam_R' holds 1 matrices that are not rotations" in msg


def test_too_few_frames():
    a = {k: (v[:1] if getattr(v, "ndim", 0) >= 2 else v) for k, v in good().items()}
    assert "the bundle has 1 frame(s), at least 2 are needed" in problems_of(a)


@pytest.mark.parametrize("fps", [0.0, -5.0, 1000.0])
def test_bad_fps(fps):
    a = good()
    a["fps"] = np.float64(fps)
    assert f"'fps' is {fps}, expected 0 < fps <= 240" in problems_of(a)


def test_frame_counts_disagree():
    a = good()
    a["cam_t"] = np.zeros((T + 2, 3))
    assert "frame counts disagree" in problems_of(a) and "cam_t has 7" in problems_of(a)


def test_absurd_focal_length():
    a = good()
    a["cam_intrinsics"][:, :2] = 5.0
    assert "focal lengths range over [5.0, 5.0] px, expected within [0.1, 20] x image width" in problems_of(a)


def test_every_problem_is_listed_at_once():
    a = good()
    a["fps"] = np.float64(-1)
    a["cam_R"][0] *= 2.0
    msg = problems_of(a)
    assert "'fps' is -1.0" in msg and "'cam_R' holds 1 matrices" in msg


def test_frames_without_detections_are_allowed_but_not_all():
    a = good()
    a["keypoints"][1:, :, 2] = 0.0
    assert "fewer than 2 frames have any detected keypoint" in problems_of(a)
    a = good()
    a["keypoints"][2, :, 2] = 0.0
    assert validate_bundle_arrays(a).num_frames == T


def test_smpl_axis_angle_is_converted():
    a = good()
    del a["init_local_rotmats"]
    aa = np.zeros((T, 24, 3))
    aa[:, 1] = [0.0, 0.0, np.pi / 2]
    a["smpl_pose_aa"] = aa
    R = validate_bundle_arrays(a).init_local_rotmats
    assert R.shape == (T, 22, 3, 3)
    np.testing.assert_allclose(R[0, 1] @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-12)


def test_not_an_npz(tmp_path):
    p = tmp_path / "x.npz"
    p.write_bytes(b"hello")
    with pytest.raises(BundleError, match="not a readable .npz archive"):
        load_bundle(p)


@pytest.mark.parametrize(("key", "value", "words"), [
    ("format_version", np.array([1, 1]), ("'format_version' has shape (2,)", "expected ()")),
    ("format_version", np.str_("one"), ("'format_version' has dtype <U3", "an integer")),
    ("height_m", np.str_("tall"), ("'height_m' has dtype <U4", "a number in metres")),
    ("height_m", np.array([1.7, 1.8]), ("'height_m' has shape (2,)",)),
    ("init_rest_pose", np.array(["a-pose", "body"]), ("'init_rest_pose' has shape (2,)",)),
    ("init_rest_pose", np.int64(3), ("'init_rest_pose' has dtype int64", "a string")),
])
def test_scalar_fields_of_the_wrong_shape_or_type_are_problems_not_crashes(key, value, words):
    msg = problems_of({**good(), key: value})
    for w in words:
        assert w in msg, (w, msg)


@pytest.mark.parametrize(("key", "make", "words"), [
    ("fps", lambda a: np.str_("30"), ("'fps' must be a single number", "<U2")),
    ("image_size", lambda a: np.array(["640", "480"]), ("'image_size' must be two integers", "<U3")),
    ("keypoints", lambda a: a + 1j, ("'keypoints' has dtype complex128", "real numbers")),
    ("keypoints", lambda a: a.astype("U32"), ("'keypoints' has dtype <U32",)),
    ("cam_t", lambda a: a.astype(np.complex64), ("'cam_t' has dtype complex64",)),
])
def test_strings_and_complex_numbers_are_problems_not_silent_casts(key, make, words):
    """NumPy casts "30" and 1+1j to float without a word (the imaginary part dropped): each was a bundle
    accepted with numbers it never held."""
    msg = problems_of({**good(), key: make(good()[key])})
    for w in words:
        assert w in msg, (w, msg)

"""Retargeting of every skeleton group onto the canonical joints: metres, up is up, left is left, on the floor."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import SHARED_DATA as DATA
from diffopt_core.body.canonical import JOINT_INDEX as J
from diffopt_core.errors import FormatError
from diffopt_core.mocap import joint_maps
from diffopt_core.mocap.calibrate import measure_constants
from diffopt_core.mocap.resample import resample_linear
from diffopt_core.mocap.retarget import detect_skeleton, load_clip

MOCAP = DATA / "mocap"

# (file, skeleton id, is a walk whose average speed is checked)
CLIPS = [
    ("bandai/dataset-2/dataset-2_walk_normal_001.bvh.gz", "bandai", True),
    ("bandai/dataset-1/dataset-1_walk_normal_002.bvh.gz", "bandai", False),  # 6-channel joint_Root loop clip
    ("cmu/asfamc/02/02_01.amc.gz", "cmu_asf", True),
    ("cmu/fixtures/fairmotion/11_01.amc", "cmu_asf", False),
    ("cmu/fixtures/fairmotion/01_01.bvh", "cmu_bvh_fairmotion", False),
    ("cmu/fixtures/bvh11/131_02.bvh", "cmu_bvh_cgspeed", False),
    ("cmu/acrnn_dance/salsa/04.bvh", "acrnn_dance", False),
    ("cmu/acrnn_dance/martial/05.bvh", "acrnn_dance", False),
    ("cmu/iclone_bvh/007_02.bvh", "iclone_cc", True),  # CC_Base_Hip root
    ("cmu/iclone_bvh/002_01.bvh", "iclone_cc", True),  # RL_BoneRoot root
]


def _body_frame_x(x: np.ndarray, joint: int) -> np.ndarray:
    """x-coordinate of `joint` relative to the pelvis, in a yaw frame whose +Z is the feet's pointing direction
    (toe base minus ankle, both feet): independent of which side the map calls left."""
    fwd = (x[:, J["left_foot"]] - x[:, J["left_ankle"]]) + (x[:, J["right_foot"]] - x[:, J["right_ankle"]])
    yaw = np.arctan2(fwd[:, 0], fwd[:, 2])
    rel = x[:, joint] - x[:, J["pelvis"]]
    return np.cos(yaw) * rel[:, 0] - np.sin(yaw) * rel[:, 2]  # R_y(-yaw) applied, x row


@pytest.fixture(scope="module", params=CLIPS, ids=[c[0] for c in CLIPS])
def clip(request):
    rel, skel, walk = request.param
    return load_clip(MOCAP / rel), skel, walk


def test_skeleton_detected(clip):
    c, skel, _ = clip
    assert c.skeleton == skel and c.joints.shape[1:] == (22, 3) and np.isfinite(c.joints).all()


def test_metres_and_bone_lengths(clip):
    c, _, _ = clip
    x = c.joints
    femur = np.linalg.norm(x[:, J["left_knee"]] - x[:, J["left_hip"]], axis=1)
    shin = np.linalg.norm(x[:, J["right_ankle"]] - x[:, J["right_knee"]], axis=1)
    assert 0.35 < np.median(femur) < 0.5 and 0.33 < np.median(shin) < 0.5
    assert np.std(femur) < 0.01  # a rigid bone in every source rig


def test_up_is_up_and_on_the_floor(clip):
    c, _, _ = clip
    x = c.joints
    y = x[..., 1]
    assert np.median(y[:, J["head"]]) > np.median(y[:, J["neck"]]) > np.median(y[:, J["pelvis"]])
    assert np.median(y[:, J["pelvis"]]) > np.median(y[:, J["left_knee"]]) > np.median(y[:, J["left_ankle"]])
    feet = y[:, [J["left_foot"], J["right_foot"]]].min(axis=1)
    assert abs(np.quantile(y[:, [J["left_foot"], J["right_foot"]]], 0.05) - joint_maps.FOOT_REST_HEIGHT) < 1e-9
    assert np.percentile(feet, 50) < 0.1


def test_standing_root_height_and_walking_speed(clip):
    c, skel, walk = clip
    x = c.joints
    if skel != "acrnn_dance":  # martial and Indian dance are low stances (61-68 cm hips, per the data README)
        assert 0.75 < np.median(x[:, 0, 1]) < 1.1
    if walk:
        dist = np.linalg.norm(x[-1, 0, [0, 2]] - x[0, 0, [0, 2]])
        assert 1.0 < dist / ((len(x) - 1) / c.fps) < 1.8


def test_left_is_left(clip):
    c, _, _ = clip
    x = c.joints
    for name in ("left_hip", "left_shoulder", "left_knee"):
        assert np.mean(_body_frame_x(x, J[name]) > 0) > 0.8, name
        assert np.mean(_body_frame_x(x, J[name.replace("left", "right")]) < 0) > 0.8, name


def test_spine_and_collars_between_neighbours(clip):
    c, _, _ = clip
    x = c.joints
    y = np.median(x[..., 1], axis=0)
    assert y[J["pelvis"]] < y[J["spine1"]] < y[J["spine2"]] < y[J["spine3"]] < y[J["neck"]]
    assert y[J["spine3"]] < y[J["left_collar"]] < y[J["neck"]]
    across = x[:, J["left_shoulder"]] - x[:, J["right_shoulder"]]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        lateral = np.sum((x[:, J[f"{side}_collar"]] - x[:, J["neck"]]) * across, axis=1) * sign
        assert np.all(lateral > 0), side


def test_prepended_tpose_is_dropped():
    c = load_clip(MOCAP / "cmu/iclone_bvh/007_03.bvh")
    plain = load_clip(MOCAP / "cmu/iclone_bvh/007_02.bvh")
    assert c.dropped_leading == 1 and plain.dropped_leading == 0
    speed = np.linalg.norm(np.diff(c.joints[:, 0], axis=0), axis=1) * c.fps
    assert speed.max() < 5.0


def test_detection_uses_names_not_path(tmp_path: Path):
    fake = tmp_path / "bandai_looking_name.bvh"
    shutil.copy(MOCAP / "cmu/fixtures/bvh11/131_01.bvh", fake)
    assert load_clip(fake).skeleton == "cmu_bvh_cgspeed"
    with pytest.raises(FormatError, match="no known skeleton"):
        detect_skeleton(["Hips", "Spine", "Head"])


def test_derived_joint_constants_match_the_canonical_body():
    from diffopt_core.body.model import load_body

    measured = measure_constants(load_body().rest_joints(None).detach().cpu().numpy().astype(np.float64))
    assert measured["PELVIS_FRACTION"] == pytest.approx(joint_maps.PELVIS_FRACTION, abs=0.01)
    assert measured["SPINE_FRACTIONS"] == pytest.approx(joint_maps.SPINE_FRACTIONS, abs=0.01)
    assert measured["COLLAR_WEIGHTS"] == pytest.approx(joint_maps.COLLAR_WEIGHTS, abs=0.02)
    assert measured["FOOT_REST_HEIGHT"] == pytest.approx(joint_maps.FOOT_REST_HEIGHT, abs=0.003)


def test_resample_linear_is_exact_on_linear_motion():
    t = np.arange(31) / 30.0
    x = np.stack((t, 2 * t, -t), axis=-1)[:, None, :] * np.ones((1, 22, 1))
    y = resample_linear(x, 30.0, 20.0)
    assert y.shape == (21, 22, 3)
    assert np.allclose(y[:, 0, 0], np.arange(21) / 20.0) and np.allclose(y[:, 5, 1], 2 * np.arange(21) / 20.0)
    assert resample_linear(x, 30.0, 120.0).shape[0] == 121


def test_canonical_proportions_keep_directions_and_take_rest_lengths():
    from diffopt_core.body.canonical import PARENTS
    from diffopt_core.body.model import load_body
    from diffopt_core.mocap.proportions import to_target_proportions

    rest = load_body().rest_joints(None).detach().cpu().numpy().astype(np.float64)
    src = load_clip(MOCAP / "cmu/asfamc/02/02_01.amc.gz").joints
    out = to_target_proportions(src, rest)
    for j in range(1, 22):
        p = PARENTS[j]
        L = np.linalg.norm(out[:, j] - out[:, p], axis=1)
        assert np.allclose(L, np.linalg.norm(rest[j] - rest[p]), atol=1e-9)
        u_src, u_out = src[:, j] - src[:, p], out[:, j] - out[:, p]
        cos = np.sum(u_src * u_out, axis=1) / np.linalg.norm(u_src, axis=1) / L
        assert cos.min() > 1 - 1e-9
    leg = lambda x: np.median(np.linalg.norm(x[:, 4] - x[:, 1], axis=1) + np.linalg.norm(x[:, 7] - x[:, 4], axis=1))  # noqa: E731
    path_length = lambda x: np.linalg.norm(np.diff(x[:, 0], axis=0), axis=1).sum()  # noqa: E731
    ratio = path_length(out) / path_length(src)
    assert ratio == pytest.approx(leg(out) / leg(src), rel=1e-6)


def test_clip_without_frames_is_a_format_error(tmp_path: Path):
    text = (MOCAP / "cmu/fixtures/bvh11/131_01.bvh").read_bytes().decode().splitlines()
    k = next(i for i, ln in enumerate(text) if ln.startswith("Frames:"))
    (tmp_path / "empty.bvh").write_text("\n".join(text[:k] + ["Frames: 0", "Frame Time: .0083333"]) + "\n")
    with pytest.raises(FormatError, match="need at least 2 frames, found 0"):
        load_clip(tmp_path / "empty.bvh")

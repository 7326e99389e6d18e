"""Scenario generator on real mocap: determinism, ground-truth consistency, each corruption, calibration, and
scoring in the right frames (a perfect prediction scores 0; a tilted world does not)."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
import torch

from diffopt_core.body.model import load_body
from diffopt_core.eval.alignment import yaw_matrix
from diffopt_core.eval.clips import clip_name, load_mocap_clip, most_dynamic_start, segments
from diffopt_core.body.shape_fit import fit_shape
from diffopt_core.eval.ground_truth import BONE_CHILDREN, BONE_PARENTS, MocapClip, build_ground_truth
from diffopt_core.eval.inputs import measure_inputs
from diffopt_core.eval.scenario import make_scenario, true_coco_points
from diffopt_core.eval.scenario_config import (CameraConfig, KeypointNoiseConfig, PoseNoiseConfig, SlamConfig,
                                               scenario_preset)
from diffopt_core.eval.score import score_motion
from diffopt_core.geometry.arrays import project_points
from diffopt_core.io.motion import MotionData

WALK = "mocap/bandai/dataset-2/dataset-2_walk_exhausted_003.bvh.gz"
AMC = "mocap/cmu/asfamc/03/03_01.amc.gz"
CLEAN = dc.replace(
    scenario_preset("emdb-like"), name="clean",
    keypoints=KeypointNoiseConfig(sigma_px_per_1000=0.0, outlier_rate=0.0, swap_rate=0.0, occlusion_rate=0.0,
                                  frame_dropout_rate=0.0),
    pose=PoseNoiseConfig(joint_sigma_deg=0, joint_bias_deg=0, joint_slow_deg=0, root_sigma_deg=0, root_bias_deg=0,
                         root_slow_deg=0, flip_rate=0, shape_sigma=0),
    slam=SlamConfig(scale_range=(1.0, 1.0), drift_fraction=0.0, rot_drift_deg_per_s=0.0, gravity_aligned=True),
    camera=dc.replace(CameraConfig(), distance_m=6.0, image_size=(1920, 1080)))


@pytest.fixture(scope="module")
def walk(shared_data) -> MocapClip:
    return load_mocap_clip(shared_data / WALK)


def test_clip_name_matches_prior_naming(shared_data):
    assert clip_name(shared_data / WALK) == "bandai/dataset-2/dataset-2_walk_exhausted_003.bvh.gz"
    assert clip_name("/elsewhere/x.bvh") == "/elsewhere/x.bvh"


def test_trimmed_segment_is_the_most_dynamic_window():
    j = np.zeros((50, 22, 3))
    j[30:, 0, 0] = np.arange(20) * 0.1  # the pelvis moves only from frame 30
    assert most_dynamic_start(j, 20) == 30
    clip = MocapClip("x", 30.0, j)
    (seg,) = segments(clip, 30.0, "untrimmed", max_frames=40)
    assert (seg.start, seg.length) == (0, 40)


def test_same_seed_same_bundle_other_seed_differs(walk):
    cfg = scenario_preset("emdb-like")
    a, b = make_scenario(walk, cfg, 3, 0, 40), make_scenario(walk, cfg, 3, 0, 40)
    c = make_scenario(walk, cfg, 4, 0, 40)
    for key in ("keypoints", "init_local_rotmats", "cam_R", "cam_t", "body_shape"):
        np.testing.assert_array_equal(getattr(a.bundle, key), getattr(b.bundle, key))
    assert not np.allclose(a.bundle.init_local_rotmats, c.bundle.init_local_rotmats)
    # independent streams: changing the 2D noise leaves the pose noise untouched
    d = make_scenario(walk, dc.replace(cfg, keypoints=KeypointNoiseConfig(sigma_px_per_1000=20.0)), 3, 0, 40)
    np.testing.assert_array_equal(a.bundle.init_local_rotmats, d.bundle.init_local_rotmats)
    assert not np.allclose(np.nan_to_num(a.bundle.keypoints), np.nan_to_num(d.bundle.keypoints))


def test_clean_scenario_is_exact(walk):
    s = make_scenario(walk, CLEAN, 0, 0, 60)
    body = load_body()
    gt = s.truth
    with torch.no_grad():
        fk, _ = body.forward_kinematics(torch.from_numpy(gt.local_rotmats), torch.from_numpy(gt.root_trans),
                                        torch.from_numpy(gt.rest_joints))
    np.testing.assert_allclose(fk.numpy(), gt.joints_world, atol=1e-9)
    det = s.bundle.keypoints[..., 2] > 0
    assert det.mean() > 0.95
    np.testing.assert_allclose(s.bundle.keypoints[..., :2][det], s.keypoints_true[det], atol=1e-6)
    m = measure_inputs(s, body)
    assert m["init_mpjpe_mm"] < 1e-6 and m["init_pa_mpjpe_mm"] < 1e-6
    assert m["slam_scale"] == pytest.approx(1.0) and m["slam_drift_pct"] < 1e-6
    assert m["bone_residual_mm"] < 40 and m["fk_residual_mm"] < 80  # reported, not zero: mocap != body


def test_operator_keeps_the_person_in_view_at_distance(walk):
    s = make_scenario(walk, scenario_preset("emdb-like"), 0)
    d = np.linalg.norm((s.camera.centres - s.truth.joints_world[:, 0])[:, [0, 2]], axis=-1)
    assert 1.5 < np.median(d) < 6.0  # 3.5 m nominal, lagging behind a walker
    uv, z = project_points(true_coco_points(s.truth, load_body()), s.camera.R, s.camera.t, s.camera.intrinsics)
    W, H = s.bundle.image_size
    inside = (z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0) & (uv[..., 1] < H)
    assert inside.mean() > 0.8
    assert (W, H) == (1080, 1920) and s.bundle.cam_intrinsics[0, 0] == 1400.0


def test_each_keypoint_corruption_acts(walk):
    base = dc.replace(CLEAN, keypoints=KeypointNoiseConfig(sigma_px_per_1000=0.0, outlier_rate=0.0, swap_rate=0.0,
                                                           occlusion_rate=0.0, frame_dropout_rate=0.0))
    clean = make_scenario(walk, base, 1, 0, 80)
    drop = make_scenario(walk, dc.replace(base, keypoints=dc.replace(base.keypoints, frame_dropout_rate=0.3)), 1, 0, 80)
    no_det = (drop.bundle.keypoints[..., 2] == 0).all(1)
    assert 10 < no_det.sum() < 40
    swap = make_scenario(walk, dc.replace(base, keypoints=dc.replace(base.keypoints, swap_rate=0.2)), 1, 0, 80)
    err = np.linalg.norm(swap.bundle.keypoints[:, 5, :2] - clean.bundle.keypoints[:, 6, :2], axis=-1)
    assert (err < 1e-6).sum() > 5  # on swapped frames the left shoulder sits where the right one is
    out = make_scenario(walk, dc.replace(base, keypoints=dc.replace(base.keypoints, outlier_rate=0.1)), 1, 0, 80)
    e = np.linalg.norm(out.bundle.keypoints[..., :2] - out.keypoints_true, axis=-1)
    assert 0.05 < (e > 20).mean() < 0.15


def test_slam_scale_and_drift_are_measured(walk):
    cfg = dc.replace(CLEAN, slam=SlamConfig(scale_range=(0.25, 0.25), drift_fraction=0.05))
    s = make_scenario(walk, cfg, 2)
    m = measure_inputs(s)
    assert m["slam_scale"] == pytest.approx(0.25, rel=0.05)
    assert 0.3 < m["slam_drift_pct"] < 6.0
    # first-camera SLAM world: camera 0 is the identity
    np.testing.assert_allclose(s.bundle.cam_R[0], np.eye(3), atol=1e-9)
    np.testing.assert_allclose(s.bundle.cam_t[0], 0.0, atol=1e-9)


def test_emdb_like_calibration(shared_data, walk):
    """The preset's generated inputs stay near HMR2.0's EMDB figures (MPJPE ~100, PA ~60 mm) and a few px of 2D
    error per 1000 px; a change to the corruption code that moves them fails here."""
    amc = load_mocap_clip(shared_data / AMC)
    rows = [measure_inputs(make_scenario(c, scenario_preset("emdb-like"), seed, 0, 100))
            for c in (walk, amc) for seed in (0, 1)]
    mean = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
    assert 75 < mean["init_mpjpe_mm"] < 130, mean
    assert 45 < mean["init_pa_mpjpe_mm"] < 75, mean
    assert 3 < mean["kp2d_median_px_per_1000"] < 10, mean
    assert 0.5 < mean["slam_drift_pct"] < 6, mean


def test_shape_fit_recovers_body_bone_lengths():
    body = load_body()
    s0 = torch.tensor([0.5, -0.3, 0.2, 0.0, 0.1, -0.2, 0.0, 0.1, 0.0, 0.0], dtype=torch.float64)
    r = body.rest_joints(s0)
    assert fit_shape((r[BONE_CHILDREN] - r[BONE_PARENTS]).norm(dim=-1).numpy(), body).rms_mm < 2.0
    gt = build_ground_truth(MocapClip("body", 30.0, np.repeat(r.numpy()[None], 5, 0)), 30.0, body=body)
    assert gt.fk_residual_mm < 2.0 and gt.bone_residual_mm < 2.0


def _truth_as_motion(s, yaw: float = 0.0, shift=(0.0, 0.0, 0.0), tilt: float = 0.0) -> MotionData:
    """The ground truth expressed in another world (x' = M x + d), with the camera moved along."""
    gt = s.truth
    c, sn = np.cos(tilt), np.sin(tilt)
    M = yaw_matrix(yaw) @ np.array([[1, 0, 0], [0, c, -sn], [0, sn, c]])
    d = np.asarray(shift)
    local = gt.local_rotmats.copy()
    local[:, 0] = M @ local[:, 0]
    cam_R = s.camera.R @ M.T
    return MotionData(fps=s.bundle.fps, local_rotmats=local, root_trans=gt.root_trans @ M.T + d,
                      rest_joints=gt.rest_joints, joints_world=gt.joints_world @ M.T + d, cam_R=cam_R,
                      cam_t=s.camera.t - np.einsum("tij,j->ti", cam_R, d), cam_intrinsics=s.camera.intrinsics,
                      image_size=np.asarray(s.bundle.image_size), body_model="anny-canonical-22",
                      body_shape=gt.body_shape, prior_used=False, config_json="{}", software_version="test")


def test_score_perfect_prediction_in_any_world_is_zero_but_tilt_is_not(walk):
    s = make_scenario(walk, scenario_preset("emdb-like"), 0, 0, 60)
    moved = score_motion(_truth_as_motion(s, yaw=2.0, shift=(3.0, 0.0, -1.0)), s)
    for fam in ("local", "glamr"):
        for k, v in moved[fam].items():
            assert v == pytest.approx(0.0, abs=1e-3), (fam, k)
    assert moved["emdb2"]["w_mpjpe100"] < 1e-3 and moved["emdb2"]["rte_pct"] < 1e-6
    assert moved["plausibility"]["reprojection_px"] < 60  # against noisy detections, incl. outliers
    tilted = score_motion(_truth_as_motion(s, tilt=0.2), s, with_vertices=False)
    assert tilted["local"]["mpjpe"] == pytest.approx(0.0, abs=1e-6)  # camera frame: the tilt cancels
    assert tilted["glamr"]["g_mpjpe"] > 50.0  # glamr removes yaw only, never pitch
    raised = score_motion(_truth_as_motion(s, shift=(0.0, 0.5, 0.0)), s, with_vertices=False)
    assert raised["glamr"]["g_mpjpe"] == pytest.approx(500.0)  # metres in, millimetres out, +Y kept

"""The global path from the body: the shipped odometer on real held-out mocap, the camera-from-person start, the foot
lock and the floor. Clips are held out from the odometer's (and the prior's) training (`prior.dataset`)."""

from __future__ import annotations

import dataclasses
from unittest import mock

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from diffopt_core.body.canonical import FOOT_JOINTS, JOINT_INDEX
from diffopt_core.body.model import load_body
from diffopt_core.errors import ConfigError
from diffopt_core.eval.clips import load_mocap_clip, segments
from diffopt_core.eval.protocols import g_mpjpe
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import scenario_preset
from diffopt_core.fit import fit, fit_preset, initial_motion
from diffopt_core.fit.body_path import BodyPathConfig, consistency_trust, fuse_path, pan_trust, travel_heading_offset
from diffopt_core.fit.losses import foot_contact_terms, lock_points
from diffopt_core.fit.start import prepare_start
from diffopt_core.odometer import load_default_odometer
from diffopt_core.odometer.evaluate import contact_f1
from diffopt_core.odometer.features import targets
from diffopt_core.prior.dataset import is_held_out

WALK = "bandai/dataset-2/dataset-2_walk_exhausted_015.bvh.gz"
ITERS = {"warmup": 60, "guidance": 40, "finetune": 60}


@pytest.fixture(scope="module")
def odometer():
    model = load_default_odometer()
    assert model is not None, "the shipped odometer checkpoint is missing (diffopt_core/odometer/checkpoints)"
    return model


@pytest.fixture(scope="module")
def walk(shared_data):
    assert is_held_out(WALK, 0.05)
    return load_mocap_clip(shared_data / "mocap" / WALK)


@pytest.fixture(scope="module")
def follow_scene(walk):
    """The walk's most dynamic 100 frames filmed by the emdb-like follow camera."""
    cfg = scenario_preset("emdb-like")
    seg = segments(walk, cfg.fps, "trimmed")[0]
    return make_scenario(seg.clip, cfg, seed=3, start=seg.start, num_frames=seg.length)


def pan_camera(bundle):
    """What visual odometry gives when it reads a follow shot as a pan: every centre at the first one."""
    C0 = -bundle.cam_R[0].T @ bundle.cam_t[0]
    return dataclasses.replace(bundle, cam_t=-np.einsum("tab,b->ta", bundle.cam_R, C0))


def net_walk(joints: np.ndarray) -> float:
    return float(np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]))


def test_odometer_finds_the_contacts_and_the_speed_of_a_held_out_walk(follow_scene, odometer):
    """On the true motion and on the regressor-like initial poses the fit starts from (emdb-like noise)."""
    fps = follow_scene.bundle.fps
    truth_joints = torch.as_tensor(follow_scene.truth.joints_world, dtype=torch.float32)
    truth = targets(truth_joints, fps).numpy()
    body = load_body()
    start = prepare_start(follow_scene.bundle, body)
    noisy, _ = body.forward_kinematics(start.theta_init, torch.zeros_like(start.x_init), start.rest_joints)
    for joints, min_f1 in ((truth_joints, 0.9), (noisy.float(), 0.8)):
        out = odometer.predict(joints, fps)
        assert contact_f1(out.contact.numpy(), truth[:, :4]) >= min_f1
        speed = np.linalg.norm(out.velocity_heading.numpy(), axis=1)
        assert abs(speed.mean() - np.linalg.norm(truth[:, 4:6], axis=1).mean()) < 0.2  # m/s, a ~1.1 m/s walk


RUN = "bandai/dataset-2/dataset-2_run_feminine_008.bvh.gz"


def test_odometer_training_windows_reach_every_clip_however_short():
    """Clips shorter than the training window are sampled as often as their share of the frames."""
    from diffopt_core.odometer.data import Arrays, sample_windows

    lengths = np.array([300, 50, 30])
    frame = np.arange(lengths.sum(), dtype=np.float32)
    a = Arrays(np.repeat(frame[:, None], 126, 1), np.repeat(frame[:, None], 8, 1), lengths)
    seen, short_windows, rng = np.zeros(lengths.sum()), 0, np.random.default_rng(0)
    for _ in range(400):
        groups = sample_windows(a, rng, 32, 96)
        for x, y in groups:
            assert torch.equal(x[..., 0], y[..., 0])  # inputs and targets of the same frames
            assert (torch.diff(x[..., 0], dim=1) == 1).all()  # consecutive frames...
            segment = np.searchsorted(np.cumsum(lengths), x[..., 0].numpy(), side="right")
            assert (segment == segment[:, :1]).all()  # ...of one clip
            np.add.at(seen, x[..., 0].long().numpy().ravel(), 1)
            short_windows += len(x) if x.shape[1] < 96 else 0
    assert (seen > 0).all()
    assert short_windows / (400 * 32) == pytest.approx(80 / 380, abs=0.02)


def test_odometer_reads_a_held_out_run_at_its_speed(shared_data, odometer):
    """A 3 m/s run of 3.3 s on the fit's body, clean and with emdb-like pose noise. The net shipped before was
    trained with windows of 96 frames and so never saw a clip shorter than 4.8 s: it read every run near 2 m/s."""
    from diffopt_core.mocap.proportions import to_target_proportions
    from diffopt_core.odometer.data import corrupt_joints

    assert is_held_out(RUN, 0.05)
    clip = load_mocap_clip(shared_data / "mocap" / RUN)
    rest = load_body().rest_joints().numpy()
    joints = torch.as_tensor(to_target_proportions(clip.joints, rest), dtype=torch.float32)
    true_speed = np.linalg.norm(targets(joints, clip.fps)[:, 4:6].numpy(), axis=1).mean()
    assert true_speed > 2.5
    noisy = corrupt_joints(joints, "emdb-like", np.random.default_rng(0), clip.fps)
    for j in (joints, noisy):
        speed = np.linalg.norm(odometer.predict(j, clip.fps).velocity_heading.numpy(), axis=1).mean()
        assert speed == pytest.approx(true_speed, rel=0.15)


def test_loading_the_shipped_checkpoints_leaves_the_callers_random_generator_alone():
    """The first fit in a worker loads them under its seed: a draw there gave that fit other results than the next
    one with the same seed (0.18 m apart on the fit tests' walk)."""
    from diffopt_core.odometer.model import DEFAULT_CHECKPOINT as ODOMETER, load_odometer
    from diffopt_core.prior.checkpoint import load_checkpoint
    from diffopt_core.prior.sds import DEFAULT_CHECKPOINT as PRIOR

    torch.manual_seed(0)
    state = torch.get_rng_state()
    load_odometer(ODOMETER)
    load_checkpoint(PRIOR)
    assert torch.equal(torch.get_rng_state(), state)


def test_a_static_camera_cannot_explain_a_walk_and_the_path_follows_the_body():
    fps, T = 30.0, 90
    v = np.tile([0.0, 0.0, 1.3], (T, 1))  # the body says 1.3 m/s along +Z
    rel = np.tile([0.0, 0.0, 4.0], (T, 1))  # yet the person stays 4 m in front of a camera that never moves
    C = np.zeros((T, 3))
    cfg = BodyPathConfig()
    trust = consistency_trust(rel, C, v, fps, cfg)
    assert trust.max() == 0.0
    path = fuse_path(rel + C, v, trust, fps, cfg)
    assert path[-1, 2] - path[0, 2] == pytest.approx(1.3 * (T - 1) / fps, rel=1e-3)
    # A camera that does follow the walk is consistent and anchors the path.
    C_follow = np.stack((np.zeros(T), np.zeros(T), 1.3 * np.arange(T) / fps), axis=1)
    assert consistency_trust(rel, C_follow, v, fps, cfg).min() == 1.0


def test_an_untrusted_still_camera_is_a_pan_only_when_the_person_moves_as_the_body_says():
    fps, T = 30.0, 90
    v = np.tile([0.0, 0.0, 1.3], (T, 1))  # the body walks 1.3 m/s along +Z
    C = np.zeros((T, 3))  # the odometry fitted a rotation only: the centre stands still, its translation untrusted
    untrusted = np.zeros(T)
    cfg = BodyPathConfig()
    walk = np.stack((np.zeros(T), np.zeros(T), 4.0 + 1.3 * np.arange(T) / fps), axis=1)
    tripod = pan_trust(C, untrusted, consistency_trust(walk, C, v, fps, cfg), cfg)
    assert tripod.min() == 1.0  # the person walks away from a camera that turns after them: a pan, keep the centre
    in_place = np.tile([0.0, 0.0, 4.0], (T, 1))
    follow = pan_trust(C, untrusted, consistency_trust(in_place, C, v, fps, cfg), cfg)
    assert follow.max() == 0.0  # the person stays in frame while the legs walk: a follow shot read as a pan
    C_moving = np.stack((np.zeros(T), np.zeros(T), 1.3 * np.arange(T) / fps), axis=1)
    assert pan_trust(C_moving, untrusted, np.ones(T), cfg).max() == 0.0  # a moving, untrusted centre stays untrusted


@pytest.mark.slow
def test_the_fit_walks_when_the_camera_translation_is_zeroed(follow_scene, odometer):
    bundle = pan_camera(follow_scene.bundle)
    truth = net_walk(follow_scene.truth.joints_world)
    assert truth > 2.0
    heuristic = initial_motion(bundle, fit_preset("fast", start="heuristic"))
    assert net_walk(heuristic.joints_world) < 0.5 * truth  # the camera-only start walks (almost) in place
    result = fit(bundle, fit_preset("fast", iters=ITERS, use_prior=False), odometer=odometer)
    assert net_walk(result.motion.joints_world) == pytest.approx(truth, rel=0.25)
    assert any("degenerate" in w for w in result.report["warnings"])
    assert result.report["start"]["path_source"] in ("body", "fused")
    gt = follow_scene.truth.joints_world
    assert g_mpjpe(result.motion.joints_world, gt) < 0.6 * g_mpjpe(heuristic.joints_world, gt)


@pytest.mark.slow
def test_planted_ankles_stand_on_the_floor(follow_scene, odometer):
    result = fit(follow_scene.bundle, fit_preset("fast", iters=ITERS, use_prior=False), odometer=odometer)
    m = result.motion
    truth = follow_scene.truth.joints_world
    ankles = [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]
    true_h = truth[:, ankles, 1] - truth[:, ankles, 1].min(0)
    planted = true_h < 0.02  # frames where the real ankle is down
    height = m.joints_world[:, ankles, 1] - m.rest_joints[ankles, 1]
    assert planted.sum() > 20
    # Before #11 the planted ankles stood 8 cm high; this scene reads 3.0 cm (2.6 before the start's scale blend).
    assert abs(float(np.median(height[planted]))) < 0.035
    feet = m.joints_world[:, list(FOOT_JOINTS), 1] - m.rest_joints[list(FOOT_JOINTS), 1]
    assert feet.min() > -0.05  # nothing sinks through the floor
    assert result.report["foot_lock"] == "auto"
    plant = result.report["foot_plant"]
    assert plant["spans"] > 4 and plant["pin_error_after_mm"] < 0.5 * plant["pin_error_before_mm"]


def test_the_lock_can_hold_the_feet_with_the_legs_alone():
    """`foot_lock_moves_root="never"`: the lock's gradient reaches the legs and the pelvis's height, never its planar
    position (on rendered video a lock that moved the path shortened it; docs/fit.md, "The foot lock on pixels")."""
    body = load_body()
    rest = body.rest_joints().detach()
    g = torch.Generator().manual_seed(0)
    rotmats = torch.as_tensor(Rotation.from_rotvec(0.2 * torch.randn(12 * 22, 3, generator=g).numpy()).as_matrix(),
                              dtype=torch.float32).reshape(12, 22, 3, 3).requires_grad_(True)
    trans = (torch.linspace(0, 1, 12)[:, None] * torch.tensor([0.3, 0.0, 1.0])).requires_grad_(True)
    contact = torch.ones(12, 4)
    for moves_root in (True, False):
        joints, _ = body.forward_kinematics(rotmats, trans, rest)
        terms = foot_contact_terms(lock_points(joints, moves_root), contact, rest[list(FOOT_JOINTS), 1], 30.0)
        g_rot, g_trans = torch.autograd.grad(terms["contact_vel"] + terms["contact_height"], (rotmats, trans))
        planar, height = g_trans[:, [0, 2]].abs().max(), g_trans[:, 1].abs().max()
        assert g_rot.abs().max() > 1e-3 and height > 1e-3
        assert (planar > 1.0) if moves_root else (planar < 1e-4)  # float32 round-off only


@pytest.mark.slow
def test_a_floor_metric_camera_keeps_the_lock_off_the_path(follow_scene, odometer):
    """"auto" holds the feet with the legs alone where the camera translation is metric from the floor, moves the
    root elsewhere, and report.json says which; "always" and "never" override it."""
    tiny = {"warmup": 5, "guidance": 3, "finetune": 3}
    metric = dataclasses.replace(follow_scene.bundle, cam_t_metric=True)
    for bundle, mode, moves in ((follow_scene.bundle, "auto", True), (metric, "auto", False),
                                (metric, "always", True), (follow_scene.bundle, "never", False)):
        report = fit(bundle, fit_preset("fast", iters=tiny, use_prior=False, foot_lock_moves_root=mode),
                     odometer=odometer).report
        assert report["foot_lock_moves_root"] is moves
    off = fit(metric, fit_preset("fast", iters=tiny, use_prior=False, foot_lock="off"), odometer=odometer).report
    assert off["foot_lock_moves_root"] is None
    with pytest.raises(ConfigError, match="foot_lock_moves_root"):
        fit_preset(foot_lock_moves_root=False)


@pytest.mark.slow
def test_foot_lock_off_is_recorded_and_drops_the_contact_terms(follow_scene, odometer):
    result = fit(follow_scene.bundle, fit_preset("fast", iters={"warmup": 5, "guidance": 3, "finetune": 3},
                                                 use_prior=False, foot_lock="off"), odometer=odometer)
    assert result.report["foot_lock"] == "off"
    assert all("contact_vel" not in s["final"] for s in result.report["stages"])
    assert result.report["foot_plant"] is None


@pytest.mark.slow
def test_a_static_camera_keeps_its_centre(follow_scene, odometer):
    """A tripod (`cam_static`, what the front-end writes for static and near-static cameras): the fit may turn the
    camera but never moves its centre, even when the input's centres jitter."""
    bundle = dataclasses.replace(follow_scene.bundle, cam_static=True)
    m = fit(bundle, fit_preset("fast", iters={"warmup": 5, "guidance": 5, "finetune": 5}, use_prior=False),
            odometer=odometer).motion
    centres = -np.einsum("tba,tb->ta", m.cam_R, m.cam_t)
    assert np.abs(centres - centres[0]).max() < 1e-5
    assert np.linalg.norm(np.diff(centres, axis=0), axis=1).sum() < 1e-3


def test_the_heading_offset_is_the_angle_between_the_two_directions_of_travel():
    fps, T = 30.0, 120
    v = np.tile([0.0, 0.0, 1.2], (T, 1))  # the body walks along its +Z at 1.2 m/s...
    angle = np.radians(12.0)  # ...but the trusted camera sees it travel 12 deg further round (+Z towards +X)
    t = np.arange(T)[:, None] / fps
    path = 1.2 * t * np.array([np.sin(angle), 0.0, np.cos(angle)])
    offset = travel_heading_offset(path, v, np.ones(T), fps, BodyPathConfig(heading_gain=1.0))
    assert np.degrees(offset) == pytest.approx(12.0, abs=0.1)
    untrusted = travel_heading_offset(path, v, np.zeros(T), fps, BodyPathConfig(heading_gain=1.0))
    assert untrusted == 0.0  # no trusted camera, no evidence
    standing = travel_heading_offset(path * 0.01, v * 0.01, np.ones(T), fps, BodyPathConfig(heading_gain=1.0))
    assert standing == 0.0  # 5 cm of travel says nothing about the heading


def test_the_start_takes_a_yaw_bias_of_the_regressor_out_of_the_path(follow_scene, odometer):
    """A regressor whose root yaw is 12 deg off turns the whole walk in the body's frame (what G-MPJPE sees);
    the travel direction the trusted camera measures takes it back out."""
    scn = follow_scene
    up_cam = scn.camera.R @ np.array([0.0, 1.0, 0.0])  # the true vertical in each camera frame
    turn = Rotation.from_rotvec(np.radians(12.0) * up_cam).as_matrix()
    rot = scn.bundle.init_local_rotmats.copy()
    rot[:, 0] = turn @ rot[:, 0]
    biased = dataclasses.replace(scn.bundle, init_local_rotmats=rot)
    body = load_body()
    gt, gR = scn.truth.joints_world, scn.truth.local_rotmats[:, 0]

    def error(path_cfg: BodyPathConfig) -> float:
        m = initial_motion(biased, fit_preset("fast", path=dataclasses.asdict(path_cfg)), body, odometer=odometer)
        return g_mpjpe(m.joints_world, gt, m.local_rotmats[:, 0], gR)

    uncorrected = error(BodyPathConfig())  # off by default (docs/fit.md, "Heading from travel")
    assert error(BodyPathConfig(heading_from_travel=True, heading_gain=1.0)) < 0.7 * uncorrected  # the whole angle
    assert error(BodyPathConfig(heading_from_travel=True)) < 0.8 * uncorrected  # 0.7 of it


def test_the_start_takes_most_of_the_slam_scale_from_the_body(follow_scene, odometer):
    """A stance-foot scale 1.5x too long is pulled most of the way (0.85 of it, geometrically) to the body's own;
    without the blend it stays where it was."""
    true = 1.0 / follow_scene.camera.slam_scale
    body = load_body()
    with mock.patch("diffopt_core.fit.start.stance_foot_scale", lambda *_: 1.5 * true):
        blended = prepare_start(follow_scene.bundle, body, odometer, BodyPathConfig())
        alone = prepare_start(follow_scene.bundle, body, odometer, BodyPathConfig(blend_max_speed_ms=0.0))
    assert alone.slam_scale == pytest.approx(1.5 * true)
    assert alone.scale_source == "stance-foot"
    assert blended.scale_source == "stance-foot+body"
    assert 0.95 * true < blended.slam_scale < 1.12 * true

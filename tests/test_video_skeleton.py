"""Landmarks -> COCO-17, canonical joints, initial articulation (root = R_cam_from_pelvis), root translation, up."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from diffopt_core.body.canonical import COCO17_NAMES, JOINT_INDEX
from diffopt_core.body.model import forward_kinematics, load_body
from diffopt_core.video.gravity import GravityConfig, estimate_up, world_from_up
from diffopt_core.video.keypoints import COCO17_FROM_MP, MP_INDEX, box_iou, mediapipe_to_coco17
from diffopt_core.video.skeleton import (initial_articulation, landmarks_to_canonical_joints, ray_rotation,
                                         solve_root_translation)

FACING_CAMERA = np.diag([1.0, -1.0, -1.0])  # R_cam_from_pelvis of an upright body facing the camera


@pytest.fixture(scope="module")
def rest() -> np.ndarray:
    return load_body().rest_joints().detach().double().numpy()


def _pose(rest: np.ndarray, root: np.ndarray, limb_deg: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Canonical joints (T, 22, 3) posed with root rotations (T, 3, 3) and random limb rotations (no spine bend)."""
    T = root.shape[0]
    rng = np.random.default_rng(seed)
    local = np.tile(np.eye(3), (T, 22, 1, 1))
    local[:, 0] = root
    for name in ("left_hip", "right_hip", "left_knee", "right_knee", "left_shoulder", "right_shoulder",
                 "left_elbow", "right_elbow"):
        local[:, JOINT_INDEX[name]] = Rotation.from_rotvec(np.radians(limb_deg) * rng.normal(size=(T, 3))).as_matrix()
    joints, _ = forward_kinematics(torch.from_numpy(local), torch.zeros(T, 3, dtype=torch.float64),
                                   torch.from_numpy(rest))
    return joints.numpy(), local


def _landmarks(joints: np.ndarray, root: np.ndarray) -> np.ndarray:
    """MediaPipe-like 33 landmarks from canonical joints (heel/toe chosen so the foot lands on the joint)."""
    T = joints.shape[0]
    lm = np.zeros((T, 33, 3))
    j = lambda n: joints[:, JOINT_INDEX[n]]  # noqa: E731
    for side in ("left", "right"):
        for part in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"):
            lm[:, MP_INDEX[f"{side}_{part}"]] = j(f"{side}_{part}")
        d = j(f"{side}_foot") - j(f"{side}_ankle")
        lm[:, MP_INDEX[f"{side}_heel"]] = j(f"{side}_ankle") - 0.4 * d
        lm[:, MP_INDEX[f"{side}_foot_index"]] = j(f"{side}_ankle") + 1.6 * d
    left = root[:, :, 0]  # the body's left axis in the camera frame
    lm[:, MP_INDEX["left_ear"]] = j("head") + 0.07 * left
    lm[:, MP_INDEX["right_ear"]] = j("head") - 0.07 * left
    hip_mid = 0.5 * (j("left_hip") + j("right_hip"))
    return lm - hip_mid[:, None]  # MediaPipe world landmarks are centred on the hips


def test_coco_mapping_and_confidence() -> None:
    names = list(MP_INDEX)
    assert [names[i] for i in COCO17_FROM_MP] == list(COCO17_NAMES)
    lm = np.random.default_rng(0).uniform(0, 100, (2, 33, 3))
    lm[..., 2] = 0.8
    lm[1, :, 2] = np.nan
    coco = mediapipe_to_coco17(lm)
    assert coco.shape == (2, 17, 3)
    assert np.allclose(coco[0, :, :2], lm[0, COCO17_FROM_MP, :2])
    assert np.allclose(coco[0, :, 2], 0.8) and np.all(coco[1, :, 2] == 0.0)


def test_root_orientation_in_camera_frame(rest: np.ndarray) -> None:
    # Facing the camera, then turned about the vertical, then leaning towards the camera.
    yaw = Rotation.from_euler("y", [[0.0], [40.0], [-120.0], [90.0]], degrees=True).as_matrix()
    lean = Rotation.from_euler("x", [[0.0], [0.0], [0.0], [20.0]], degrees=True).as_matrix()
    root = lean @ FACING_CAMERA[None] @ yaw
    joints, _ = _pose(rest, root, limb_deg=15.0)
    rotmats = initial_articulation(_landmarks(joints, root), np.ones(4, dtype=bool), rest)
    err = np.degrees(np.linalg.norm(Rotation.from_matrix(np.swapaxes(rotmats[:, 0], 1, 2) @ root).as_rotvec(), axis=1))
    assert err.max() < 3.0, err
    assert np.allclose(rotmats[0, 0], FACING_CAMERA, atol=0.05)


def test_limb_directions_reproduced(rest: np.ndarray) -> None:
    root = np.tile(FACING_CAMERA, (3, 1, 1))
    joints, _ = _pose(rest, root, limb_deg=25.0, seed=3)
    lm = _landmarks(joints, root)
    rotmats = initial_articulation(lm, np.ones(3, dtype=bool), rest)
    target = landmarks_to_canonical_joints(lm, rest)
    fk, _ = forward_kinematics(torch.from_numpy(rotmats), torch.zeros(3, 3, dtype=torch.float64), torch.from_numpy(rest))
    fk = fk.numpy()
    for parent, child in (("left_knee", "left_ankle"), ("right_elbow", "right_wrist"), ("left_hip", "left_knee")):
        a = fk[:, JOINT_INDEX[child]] - fk[:, JOINT_INDEX[parent]]
        b = target[:, JOINT_INDEX[child]] - target[:, JOINT_INDEX[parent]]
        cos = (a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0


def test_absent_frames_copy_nearest(rest: np.ndarray) -> None:
    root = np.tile(FACING_CAMERA, (4, 1, 1))
    joints, _ = _pose(rest, root, limb_deg=10.0)
    lm = _landmarks(joints, root)
    present = np.array([False, True, False, True])
    lm[~present] = np.nan
    rotmats = initial_articulation(lm, present, rest)
    assert np.isfinite(rotmats).all()
    assert np.allclose(rotmats[0], rotmats[1]) and np.allclose(rotmats[2], rotmats[1])
    nobody = initial_articulation(lm, np.zeros(4, dtype=bool), rest)
    assert np.allclose(nobody[:, 0], FACING_CAMERA) and np.allclose(nobody[:, 1:], np.eye(3))


def test_root_translation_from_projection(rest: np.ndarray) -> None:
    root = np.tile(FACING_CAMERA, (2, 1, 1))
    joints, _ = _pose(rest, root, limb_deg=10.0)
    lm = _landmarks(joints, root)
    t_true = np.array([[0.3, -0.2, 4.0], [-0.5, 0.1, 2.5]])
    K = np.array([[1000.0, 1000.0, 640.0, 360.0]] * 2)
    cam = lm + t_true[:, None]
    image = np.zeros((2, 33, 3))
    image[..., 0] = K[:, None, 0] * cam[..., 0] / cam[..., 2] + K[:, None, 2]
    image[..., 1] = K[:, None, 1] * cam[..., 1] / cam[..., 2] + K[:, None, 3]
    image[..., 2] = 1.0
    image[:, [0, 1, 2, 3, 4, 5, 6, 9, 10, 17, 18, 19, 20, 21, 22], 2] = 0.0  # landmarks the test did not place
    assert np.allclose(solve_root_translation(lm, image, K), t_true, atol=1e-6)


def test_ray_rotation() -> None:
    K = np.array([[500.0, 500.0, 320.0, 240.0]] * 2)
    R = ray_rotation(np.array([[320.0, 240.0], [820.0, 240.0]]), K)
    assert np.allclose(R[0], np.eye(3))
    assert np.allclose(R[1] @ [0, 0, 1.0], np.array([1.0, 0, 1.0]) / np.sqrt(2))
    assert np.allclose(R[1] @ R[1].T, np.eye(3)) and np.isclose(np.linalg.det(R[1]), 1.0)


def test_world_up_frame() -> None:
    R = world_from_up(np.array([0.0, -1.0, 0.0]))
    assert np.allclose(R @ [0, 1.0, 0], [0, -1.0, 0])  # world +Y = camera up (-y)
    assert np.allclose(R @ [0, 0, 1.0], [0, 0, 1.0])  # world +Z = camera forward, level
    assert np.isclose(np.linalg.det(R), 1.0)
    tilted = Rotation.from_euler("x", 10, degrees=True).as_matrix() @ [0, -1.0, 0]
    R = world_from_up(tilted)
    assert np.allclose(R @ [0, 1.0, 0], tilted) and abs((R @ [0, 0, 1.0]) @ tilted) < 1e-12


def test_estimate_up_from_person(rest: np.ndarray) -> None:
    T = 10
    for tilt, source in ((12.0, "person"), (50.0, "camera")):
        # A camera pitched by `tilt`: an upright person then looks tilted in the camera frame.
        pitch = Rotation.from_euler("x", tilt, degrees=True).as_matrix()
        root = np.tile(pitch @ FACING_CAMERA, (T, 1, 1))
        joints, _ = _pose(rest, root, limb_deg=0.0)
        lm = _landmarks(joints, root)
        up, used = estimate_up(lm, np.ones(T, dtype=bool), np.tile(np.eye(3), (T, 1, 1)), 10.0)
        assert used == source
        if source == "person":
            body_up = pitch @ [0, -1.0, 0]
            assert np.degrees(np.arccos(up @ body_up)) < 3.0
        else:
            assert np.allclose(up, [0, -1.0, 0])
    up, used = estimate_up(lm, np.ones(T, dtype=bool), np.tile(np.eye(3), (T, 1, 1)), 10.0, GravityConfig(source="camera"))
    assert used == "camera"


def test_box_iou() -> None:
    a = np.array([0, 0, 10, 10.0])
    assert box_iou(a, a) == 1.0
    assert box_iou(a, np.array([20, 20, 30, 30.0])) == 0.0
    assert box_iou(a, np.array([5, 0, 15, 10.0])) == pytest.approx(50 / 150)


def test_a_flat_foot_in_the_landmarks_gives_a_flat_foot_on_the_body(rest: np.ndarray) -> None:
    """MediaPipe's heel and toe-tip landmarks lie on the sole; its ankle sits above and in front of the heel. A flat
    sole must give the rest pose's foot pitch (toe joint 5.5 cm below the ankle), and a sole pitched toes-up by 20
    degrees must pitch the foot bone up with it, whatever the ankle's offset from the heel."""
    root = np.tile(FACING_CAMERA, (2, 1, 1))
    joints, _ = _pose(rest, root, limb_deg=0.0)
    lm = _landmarks(joints, root)
    bone = rest[JOINT_INDEX["left_foot"]] - rest[JOINT_INDEX["left_ankle"]]
    down = np.array([0.0, 1.0, 0.0])  # camera +Y; the body faces the camera, so its forward is camera -Z
    soles = {0: np.array([0.0, 0.0, -1.0]), 1: np.array([0.0, -np.sin(np.radians(20)), -np.cos(np.radians(20))])}
    for frame, sole in soles.items():
        heel = lm[frame, MP_INDEX["left_ankle"]] + 0.07 * down + 0.06 * np.array([0.0, 0.0, 1.0])
        lm[frame, MP_INDEX["left_heel"]] = heel
        lm[frame, MP_INDEX["left_foot_index"]] = heel + 0.26 * sole
    out = landmarks_to_canonical_joints(lm, rest)
    foot = out[:, JOINT_INDEX["left_foot"]] - out[:, JOINT_INDEX["left_ankle"]]
    assert foot[0] @ down == pytest.approx(-bone[1], abs=0.005)  # flat: the rest pose's drop below the ankle
    rest_pitch = np.degrees(np.arctan2(-bone[1], np.hypot(bone[0], bone[2])))  # bone below the sole, degrees
    pitch = np.degrees(np.arctan2(foot[1] @ down, -foot[1, 2]))
    assert pitch == pytest.approx(rest_pitch - 20.0, abs=1.0)
    assert np.linalg.norm(foot, axis=1) == pytest.approx(np.linalg.norm(bone), abs=1e-6)

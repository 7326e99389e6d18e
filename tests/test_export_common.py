"""Shared inputs of the export tests: a real motion (Bandai mocap on the canonical body) and tool lookups.

`real_motion()` reads a real walking take from ../shared/data, maps its 22 joints onto the canonical layout,
solves the canonical local rotations on the canonical body's rest skeleton (`diffopt_core.body.ik`), puts it in
the fit's world frame (first pelvis on the ground at the origin, first heading +Z) and adds a camera that follows
the walker from the side, as a fit's refined camera would. The helpers' own checks are the tests below.
"""

from __future__ import annotations

import os
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from conftest import REPO_ROOT as REPO, SHARED_DATA
from diffopt_core import __version__
from diffopt_core.body.canonical import JOINT_INDEX, JOINT_NAMES
from diffopt_core.body.ik import joints_to_local_rotmats
from diffopt_core.body.model import BODY_MODEL_NAME, forward_kinematics, load_body
from diffopt_core.io.bvh import forward_kinematics as bvh_fk
from diffopt_core.io.bvh import load_bvh
from diffopt_core.io.motion import MotionData

WALK_TAKE = SHARED_DATA / "mocap" / "bandai" / "dataset-1" / "dataset-1_walk_normal_001.bvh.gz"

_BANDAI_TO_CANONICAL = {
    "pelvis": "Hips", "left_hip": "UpperLeg_L", "right_hip": "UpperLeg_R", "spine1": "Spine",
    "left_knee": "LowerLeg_L", "right_knee": "LowerLeg_R", "left_ankle": "Foot_L", "right_ankle": "Foot_R",
    "spine3": "Chest", "left_foot": "Toes_L", "right_foot": "Toes_R", "neck": "Neck", "left_collar": "Shoulder_L",
    "right_collar": "Shoulder_R", "head": "Head", "left_shoulder": "UpperArm_L", "right_shoulder": "UpperArm_R",
    "left_elbow": "LowerArm_L", "right_elbow": "LowerArm_R", "left_wrist": "Hand_L", "right_wrist": "Hand_R",
}


def node_path() -> str | None:
    return shutil.which("node")


@lru_cache(maxsize=4)
def real_motion(frames: int = 150) -> MotionData:
    """A real walk on the canonical body, in the fit's world frame, with a following camera."""
    take = load_bvh(WALK_TAKE)
    pos = bvh_fk(take, scale=0.01, translation="replace")[:frames]  # Bandai: cm, Y up, positions replace
    target = np.zeros((pos.shape[0], 22, 3))
    for j, name in enumerate(JOINT_NAMES):
        if name != "spine2":
            target[:, j] = pos[:, take.index(_BANDAI_TO_CANONICAL[name])]
    s1, s3 = JOINT_INDEX["spine1"], JOINT_INDEX["spine3"]
    target[:, JOINT_INDEX["spine2"]] = 0.5 * (target[:, s1] + target[:, s3])
    target = _to_fit_world(target)

    body = load_body()
    shape = torch.zeros(body.num_shape, dtype=torch.float64)
    shape[0] = 0.8  # not the mean subject, so the shape path is exercised
    rest = body.rest_joints(shape)
    target_t = torch.as_tensor(target)
    local = joints_to_local_rotmats(target_t, rest)
    # Keep the pelvis where the mocap has it, but lift the body so its lowest foot point meets the floor.
    joints, _ = forward_kinematics(local, target_t[:, 0], rest)
    lift = -float(joints[..., 1].min())
    root = target_t[:, 0] + torch.tensor([0.0, lift, 0.0], dtype=torch.float64)
    joints, _ = forward_kinematics(local, root, rest)
    cam_R, cam_t = _follow_camera(joints[:, 0].numpy())
    T = joints.shape[0]
    return MotionData(
        fps=float(round(take.fps, 3)), local_rotmats=local.numpy(), root_trans=root.numpy(),
        rest_joints=rest.numpy(), joints_world=joints.numpy(), cam_R=cam_R, cam_t=cam_t,
        cam_intrinsics=np.tile([1000.0, 1000.0, 640.0, 360.0], (T, 1)), image_size=np.array([1280, 720]),
        body_model=BODY_MODEL_NAME, body_shape=shape.numpy(), prior_used=False, config_json="{}",
        software_version=__version__,
    )


def _to_fit_world(joints: np.ndarray) -> np.ndarray:
    """Yaw so the first frame faces +Z (left = +X), first pelvis projected to the ground at the origin."""
    left = joints[0, JOINT_INDEX["left_hip"]] - joints[0, JOINT_INDEX["right_hip"]]
    fwd = np.cross(left, [0.0, 1.0, 0.0])
    yaw = np.arctan2(fwd[0], fwd[2])
    c, s = np.cos(-yaw), np.sin(-yaw)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    out = joints @ R.T
    origin = out[0, 0] * np.array([1.0, 0.0, 1.0])
    return out - origin


def _follow_camera(pelvis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV R_cam_from_world, t per frame: a camera 4 m to the walker's left at 1.5 m, looking at the pelvis."""
    T = pelvis.shape[0]
    kernel = np.ones(15) / 15
    smooth = np.stack([np.convolve(np.pad(pelvis[:, k], 7, mode="edge"), kernel, "valid") for k in range(3)], -1)
    centre = smooth + np.array([4.0, 0.0, 0.0])
    centre[:, 1] = 1.5
    R = np.empty((T, 3, 3))
    for i in range(T):
        z = pelvis[i] - centre[i]
        z /= np.linalg.norm(z)
        x = np.cross([0.0, -1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R[i] = np.stack([x, np.cross(z, x), z])
    t = -np.einsum("tij,tj->ti", R, centre)
    return R, t


def test_real_motion_is_a_walk_on_the_floor() -> None:
    m = real_motion()
    assert m.local_rotmats.shape == (150, 22, 3, 3) and abs(m.fps - 30.0) < 1e-3
    ground = np.linalg.norm(m.root_trans[-1, [0, 2]] - m.root_trans[0, [0, 2]])
    assert ground > 1.0, f"the walk should cover more than 1 m, covers {ground:.2f} m"
    assert abs(float(m.joints_world[..., 1].min())) < 1e-6
    assert np.allclose(m.root_trans[0, [0, 2]], 0.0, atol=1e-9)
    # The camera looks at the pelvis: it projects to the principal point's column.
    Xc = np.einsum("ij,j->i", m.cam_R[0], m.root_trans[0]) + m.cam_t[0]
    assert Xc[2] > 1.0 and abs(Xc[0] / Xc[2]) < 1e-9

"""Rotation conversions, FK and IK: round trips and a float64 gradcheck."""

from __future__ import annotations

import pytest
import torch

from diffopt_core.body.ik import joints_to_local_rotmats
from diffopt_core.body.model import forward_kinematics, load_body
from diffopt_core.geometry import rotations as rot


@pytest.fixture
def R() -> torch.Tensor:
    torch.manual_seed(0)
    return rot.axis_angle_to_rotmat(torch.randn(200, 3, dtype=torch.float64) * 2)


def test_6d_round_trip(R):
    torch.testing.assert_close(rot.rot6d_to_rotmat(rot.rotmat_to_rot6d(R)), R)


def test_quaternion_round_trip_and_sign(R):
    q = rot.rotmat_to_quat(R)
    assert (q[:, 3] >= 0).all()
    torch.testing.assert_close(rot.quat_to_rotmat(q), R)


def test_axis_angle_round_trip_including_pi(R):
    torch.testing.assert_close(rot.axis_angle_to_rotmat(rot.rotmat_to_axis_angle(R)), R)
    flip = rot.axis_angle_to_rotmat(torch.tensor([[0.0, torch.pi, 0.0]], dtype=torch.float64))
    torch.testing.assert_close(rot.axis_angle_to_rotmat(rot.rotmat_to_axis_angle(flip)), flip)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "ZYX", "YXZ"])
def test_euler_round_trip(order):
    torch.manual_seed(1)
    ang = (torch.rand(100, 3, dtype=torch.float64) - 0.5) * torch.tensor([6.0, 3.0, 6.0], dtype=torch.float64)
    R = rot.euler_to_rotmat(ang, order)
    torch.testing.assert_close(rot.euler_to_rotmat(rot.rotmat_to_euler(R, order), order), R)


def test_euler_convention_is_intrinsic_product():
    a = torch.tensor([0.3, -0.2, 0.7], dtype=torch.float64)
    expected = rot.axis_rotmat("Z", a[0]) @ rot.axis_rotmat("X", a[1]) @ rot.axis_rotmat("Y", a[2])
    torch.testing.assert_close(rot.euler_to_rotmat(a, "ZXY"), expected)


def test_fk_gradcheck():
    body = load_body()
    rest = body.rest_joints()
    torch.manual_seed(2)
    d6 = rot.rotmat_to_rot6d(rot.axis_angle_to_rotmat(0.3 * torch.randn(2, 22, 3, dtype=torch.float64)))
    d6.requires_grad_(True)
    trans = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(lambda d, t: forward_kinematics(rot.rot6d_to_rotmat(d), t, rest)[0], (d6, trans))


def test_ik_inverts_fk_exactly_on_the_same_skeleton():
    body = load_body()
    rest = body.rest_joints()
    torch.manual_seed(3)
    L = rot.axis_angle_to_rotmat(0.5 * torch.randn(30, 22, 3, dtype=torch.float64))
    joints, _ = body.forward_kinematics(L, torch.randn(30, 3, dtype=torch.float64), rest)
    joints2, _ = body.forward_kinematics(joints_to_local_rotmats(joints, rest), joints[:, 0], rest)
    assert (joints2 - joints).norm(dim=-1).max() < 1e-9


def test_body_is_upright_facing_plus_z_with_left_on_plus_x():
    body = load_body()
    j = body.rest_joints()
    from diffopt_core.body.canonical import JOINT_INDEX as J

    assert j[J["head"], 1] > j[J["pelvis"], 1] > j[J["left_knee"], 1] > j[J["left_ankle"], 1] > 0
    assert j[J["left_hip"], 0] > 0 > j[J["right_hip"], 0]
    assert j[J["left_foot"], 2] > j[J["left_ankle"], 2]  # toes point forward (+Z)
    face = body.rest_face_points()
    assert face[0, 2] > j[J["head"], 2]  # the nose is in front of the head joint
    assert 1.5 < body.height() < 1.9


def test_skinning_rest_pose_is_identity_and_weights_are_valid():
    body = load_body()
    eye = torch.eye(3, dtype=torch.float64).expand(1, 22, 3, 3)
    rest = body.rest_joints()
    posed = body.skin(eye, rest[None, 0])
    assert (posed[0] - body.rest_vertices()).abs().max() < 1e-6
    w = torch.as_tensor(body.skin_weights)
    assert (w >= 0).all() and torch.allclose(w.sum(1), torch.ones(w.shape[0]), atol=1e-5)


def test_skinning_matches_a_per_influence_reference():
    body = load_body()
    torch.manual_seed(5)
    L = rot.axis_angle_to_rotmat(0.4 * torch.randn(2, 22, 3, dtype=torch.float64))
    trans = torch.randn(2, 3, dtype=torch.float64)
    posed = body.skin(L, trans)
    rest_j, verts = body.rest_joints(), body.rest_vertices()
    joints, G = body.forward_kinematics(L, trans, rest_j)
    idx = torch.as_tensor(body.skin_joints.astype("int64"))
    w = torch.as_tensor(body.skin_weights, dtype=torch.float64)
    ref = sum(w[:, k, None] * ((G[:, idx[:, k]] @ (verts - rest_j[idx[:, k]])[..., None])[..., 0] + joints[:, idx[:, k]])
              for k in range(4))
    assert (posed - ref).abs().max() < 1e-9


def test_a_camera_rotation_bias_turns_the_camera_about_its_centre_when_the_bias_is_on_the_centre():
    """The fit's per-frame rotation bias on a camera 20 m from the world origin: on t it swings the centre by about
    |t| x the angle (0.35 m for a degree); on the centre the camera turns in place."""
    from diffopt_core.camera.refinement import CameraRefinement

    T = 4
    R_in = torch.eye(3).repeat(T, 1, 1)
    centres = torch.tensor([[0.0, 1.5, -20.0 + i] for i in range(T)])
    t_in = -(R_in @ centres[..., None])[..., 0]
    K = torch.tensor([[1000.0, 1000.0, 640.0, 360.0]]).repeat(T, 1)
    angle = torch.deg2rad(torch.tensor(1.0))
    turned = torch.stack((torch.cos(angle), torch.tensor(0.0), -torch.sin(angle), torch.tensor(0.0),
                          torch.tensor(1.0), torch.tensor(0.0)))
    moved = {}
    for bias_on in ("translation", "centre"):
        cam = CameraRefinement(R_in, t_in, K, bias_on=bias_on)
        with torch.no_grad():
            cam.b_R += turned - rot.rotmat_to_rot6d(torch.eye(3))
        R, t = cam.rotation(), cam.translation()
        assert torch.allclose(R[0] @ R[0].T, torch.eye(3), atol=1e-5)
        moved[bias_on] = float((-(R.transpose(1, 2) @ t[..., None])[..., 0] - centres).norm(dim=-1).max())
    assert moved["centre"] < 1e-4
    assert moved["translation"] > 0.3

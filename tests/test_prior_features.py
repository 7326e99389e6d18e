"""Motion features: exact round trip, invariances, mirror, contacts, resampling, differentiability."""

from __future__ import annotations

import math

import pytest
import torch

from diffopt_core.body.canonical import JOINT_INDEX
from diffopt_core.errors import ConfigError
from diffopt_core.body.canonical import FOOT_JOINTS
from diffopt_core.prior.features import (FEATURE_DIM, SL_CONTACT, SL_LOCAL, SL_ROOT_VEL, SL_VEL, SL_YAW,
                                         features_to_joints, foot_steps, heading_vectors, initial_pose,
                                         joints_to_features, mirror_joints, resample_to_fps)
from diffopt_core.prior.synthetic import walking_motion


def _yaw(j: torch.Tensor, angle: float, shift: tuple[float, float]) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    R = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=j.dtype)
    return j @ R.T + torch.tensor([shift[0], 0.0, shift[1]], dtype=j.dtype)


def test_round_trip_is_exact_from_the_initial_pose() -> None:
    j = walking_motion(80, turn_rate=0.6, yaw0=2.5, dtype=torch.float64)
    f = joints_to_features(j)
    assert f.shape == (79, FEATURE_DIM)
    yaw0, xz0 = initial_pose(j)
    torch.testing.assert_close(features_to_joints(f, yaw0, xz0), j[:-1], atol=1e-10, rtol=0)


def test_foot_steps_are_the_decoded_feet_moving_and_match_the_velocity_block() -> None:
    j = walking_motion(60, turn_rate=0.8, yaw0=1.0, dtype=torch.float64)
    f = joints_to_features(j)
    steps = foot_steps(f)
    vel = f[:, SL_VEL].unflatten(-1, (22, 3))[:-1, list(FOOT_JOINTS)]
    torch.testing.assert_close(steps, vel, atol=1e-12, rtol=0)
    decoded = features_to_joints(f)[:, list(FOOT_JOINTS)]
    world = decoded[1:] - decoded[:-1]
    assert torch.allclose(world.norm(dim=-1), steps.norm(dim=-1), atol=1e-12)
    batched = foot_steps(torch.stack((f, f.flip(0))))
    torch.testing.assert_close(batched[0], steps)
    slid = f.clone()
    slid[:, SL_ROOT_VEL] += 0.01  # the root drifts 1 cm a frame while the legs do the same thing
    assert torch.allclose((foot_steps(slid) - steps).norm(dim=-1), torch.full((58, 4), 0.01 * 2 ** 0.5,
                                                                            dtype=torch.float64))


def test_default_inverse_starts_at_origin_facing_plus_z() -> None:
    j = walking_motion(40, yaw0=1.0, dtype=torch.float64)
    r = features_to_joints(joints_to_features(j))
    assert r[0, 0, [0, 2]].abs().max() < 1e-12
    sc = heading_vectors(r[:1])[0]
    torch.testing.assert_close(sc, torch.tensor([0.0, 1.0], dtype=torch.float64), atol=1e-9, rtol=0)
    # the path is the original one, rotated and shifted: equal distances travelled
    torch.testing.assert_close((r[-1, 0] - r[0, 0]).norm(), (j[-2, 0] - j[0, 0]).norm(), atol=1e-9, rtol=0)


def test_features_are_invariant_to_global_yaw_and_horizontal_shift() -> None:
    j = walking_motion(50, turn_rate=-0.4, dtype=torch.float64)
    torch.testing.assert_close(joints_to_features(_yaw(j, 2.1, (3.0, -7.0))), joints_to_features(j),
                               atol=1e-10, rtol=0)


def test_heading_of_a_body_facing_plus_z_is_zero_yaw() -> None:
    j = walking_motion(3, speed=0.0, turn_rate=0.0, dtype=torch.float64)
    torch.testing.assert_close(heading_vectors(j)[0], torch.tensor([0.0, 1.0], dtype=torch.float64),
                               atol=1e-9, rtol=0)
    f = joints_to_features(j)
    # the left hip sits on +X in the heading frame
    assert f[0, SL_LOCAL].reshape(21, 3)[JOINT_INDEX["left_hip"] - 1, 0] > 0.05


def test_mirror_swaps_left_and_right_and_flips_turning() -> None:
    j = walking_motion(30, turn_rate=0.5, dtype=torch.float64)
    m = mirror_joints(j)
    li, ri = JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]
    torch.testing.assert_close(m[:, li], j[:, ri] * torch.tensor([-1.0, 1, 1], dtype=torch.float64))
    torch.testing.assert_close(mirror_joints(m), j)
    assert (joints_to_features(j)[:, SL_YAW] > 0).all()
    assert (joints_to_features(m)[:, SL_YAW] < 0).all()
    # mirrored body is still upright and facing forward: its left hip is again on +X of the heading frame
    fm = joints_to_features(m)
    assert fm[0, SL_LOCAL].reshape(21, 3)[JOINT_INDEX["left_hip"] - 1, 0] > 0.05


def test_contacts_are_one_for_a_planted_foot_and_zero_for_a_fast_one() -> None:
    still = walking_motion(10, speed=0.0, turn_rate=0.0, cadence_hz=0.0, dtype=torch.float64)
    assert (joints_to_features(still)[:, SL_CONTACT] > 0.95).all()
    fast = still + torch.arange(10, dtype=torch.float64)[:, None, None] * torch.tensor([0.2, 0.0, 0.0],
                                                                                     dtype=torch.float64)
    assert (joints_to_features(fast)[:, SL_CONTACT] < 0.05).all()


def test_features_gradcheck_float64() -> None:
    j = walking_motion(3, turn_rate=0.3, dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(joints_to_features, (j,), eps=1e-6, atol=1e-5, fast_mode=True)


def test_resampling_30_to_20_fps_is_linear_interpolation() -> None:
    t = torch.arange(31, dtype=torch.float64) / 30.0  # 1 s at 30 fps
    x = (t[:, None, None] * torch.tensor([1.0, 2.0, -3.0], dtype=torch.float64)).expand(31, 22, 3)
    y = resample_to_fps(x, 30.0)
    assert y.shape == (21, 22, 3)
    t20 = torch.arange(21, dtype=torch.float64) / 20.0
    torch.testing.assert_close(y[:, 5], t20[:, None] * torch.tensor([1.0, 2.0, -3.0], dtype=torch.float64))


def test_resampling_is_differentiable_and_identity_at_20_fps() -> None:
    x = torch.randn(25, 22, 3, dtype=torch.float64, requires_grad=True)
    assert resample_to_fps(x, 20.0) is x
    y = resample_to_fps(x, 24.0)
    y.sum().backward()
    # every output frame's interpolation weights sum to 1
    assert torch.isclose(x.grad.sum(), torch.tensor(float(y.numel()), dtype=torch.float64))


def test_bad_input_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"\(T, 22, 3\)"):
        joints_to_features(torch.zeros(10, 17, 3))
    with pytest.raises(ConfigError, match="at least 2 frames"):
        joints_to_features(torch.zeros(1, 22, 3))
    with pytest.raises(ConfigError, match="positive"):
        resample_to_fps(torch.zeros(5, 22, 3), 0.0)

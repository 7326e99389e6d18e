"""Position-only HumanML3D-style motion features, differentiable in torch, and their inverse.

Input: canonical joints (T, 22, 3) in a right-handed +Y-up world, metres, at 20 fps (resample first with
`resample_to_fps`). The heading is the horizontal direction the body faces, from the left-minus-right hip and
shoulder vectors (body faces +Z with its left towards +X, so forward = across x up). Features have T-1 frames:
frame t describes joints[t] and the step joints[t] -> joints[t+1]. Layout (137 = 1 + 2 + 1 + 63 + 66 + 4):

  [0]        root yaw velocity, radians per frame (heading change t -> t+1, about +Y)
  [1:3]      root planar (x, z) velocity in the heading frame of t, metres per frame
  [3]        root (pelvis) height y, metres
  [4:67]     joints 1..21 relative to the pelvis in x/z, absolute height in y, rotated into the heading frame
  [67:133]   velocities of all 22 joints (t -> t+1) in the heading frame of t, metres per frame
  [133:137]  soft foot contacts of left ankle, left foot, right ankle, right foot (1 = planted)

All features are invariant to a global yaw rotation and a horizontal translation of the motion.
"""

from __future__ import annotations

import torch
from torch import Tensor

from diffopt_core.body.canonical import FOOT_JOINTS, JOINT_INDEX, MIRROR, NUM_JOINTS
from diffopt_core.errors import ConfigError

PRIOR_FPS = 20.0
FEATURE_DIM = 137
SL_YAW = slice(0, 1)
SL_ROOT_VEL = slice(1, 3)
SL_ROOT_Y = slice(3, 4)
SL_LOCAL = slice(4, 67)
SL_VEL = slice(67, 133)
SL_CONTACT = slice(133, 137)

CONTACT_SPEED2 = 0.002
"""Squared per-frame foot speed (m^2 / frame^2 at 20 fps, i.e. 0.89 m/s) below which a foot counts as planted
(HumanML3D's threshold)."""
CONTACT_SOFTNESS = 0.0005
"""Width of the sigmoid around CONTACT_SPEED2, so contacts stay differentiable."""

_L_HIP, _R_HIP = JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"]
_L_SH, _R_SH = JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"]


def _check_joints(joints: Tensor, min_frames: int = 2) -> None:
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
        raise ConfigError(f"joints must have shape (T, {NUM_JOINTS}, 3), got {tuple(joints.shape)}")
    if joints.shape[0] < min_frames:
        raise ConfigError(f"motion needs at least {min_frames} frames, got {joints.shape[0]}")


def heading_vectors(joints: Tensor) -> Tensor:
    """(T, 22, 3) -> (T, 2) unit (sin, cos) of the yaw that maps +Z onto the body's forward direction."""
    across = (joints[:, _L_HIP] - joints[:, _R_HIP]) + (joints[:, _L_SH] - joints[:, _R_SH])
    fwd = torch.stack((-across[:, 2], across[:, 0]), dim=-1)  # (x, z) of across x (+Y)
    return fwd / fwd.norm(dim=-1, keepdim=True).clamp_min(1e-8)


def rotate_to_heading(v: Tensor, sc: Tensor) -> Tensor:
    """Apply R_y(-yaw) to (..., 3) vectors; `sc` (..., 2) holds (sin, cos) of yaw, broadcast over v."""
    s, c = sc[..., 0:1], sc[..., 1:2]
    x, y, z = v[..., 0:1], v[..., 1:2], v[..., 2:3]
    return torch.cat((c * x - s * z, y, s * x + c * z), dim=-1)


def rotate_from_heading(v: Tensor, sc: Tensor) -> Tensor:
    """Apply R_y(+yaw) to (..., 3) vectors (the inverse of `rotate_to_heading`)."""
    s, c = sc[..., 0:1], sc[..., 1:2]
    x, y, z = v[..., 0:1], v[..., 1:2], v[..., 2:3]
    return torch.cat((c * x + s * z, y, -s * x + c * z), dim=-1)


def soft_contacts(joints: Tensor) -> Tensor:
    """(T, 22, 3) -> (T-1, 4) soft contact of the four foot joints from their per-frame squared speed."""
    speed2 = (joints[1:, list(FOOT_JOINTS)] - joints[:-1, list(FOOT_JOINTS)]).pow(2).sum(-1)
    return torch.sigmoid((CONTACT_SPEED2 - speed2) / CONTACT_SOFTNESS)


def joints_to_features(joints: Tensor) -> Tensor:
    """(T, 22, 3) joints at 20 fps -> (T-1, 137) features (see the module docstring)."""
    _check_joints(joints)
    sc = heading_vectors(joints)  # (T, 2)
    s0, c0, s1, c1 = sc[:-1, 0], sc[:-1, 1], sc[1:, 0], sc[1:, 1]
    yaw_vel = torch.atan2(s1 * c0 - c1 * s0, c1 * c0 + s1 * s0)  # angle from heading t to heading t+1
    root = joints[:, 0]
    root_vel = rotate_to_heading(root[1:] - root[:-1], sc[:-1])[:, [0, 2]]
    root_y = root[:-1, 1:2]
    rel = joints[:-1, 1:] - root[:-1, None] * joints.new_tensor([1.0, 0.0, 1.0])
    local = rotate_to_heading(rel, sc[:-1, None]).reshape(-1, 63)
    vel = rotate_to_heading(joints[1:] - joints[:-1], sc[:-1, None]).reshape(-1, 66)
    contacts = soft_contacts(joints)
    return torch.cat((yaw_vel[:, None], root_vel, root_y, local, vel, contacts), dim=-1)


def features_to_joints(features: Tensor, yaw0: float | Tensor = 0.0,
                       root_xz0: tuple[float, float] | Tensor = (0.0, 0.0)) -> Tensor:
    """(T, 137) features -> (T, 22, 3) joints, integrating yaw and root velocity from `yaw0` and `root_xz0`.

    The defaults put frame 0's pelvis above the origin facing +Z. Joint velocities and contacts are not used.
    """
    if features.ndim != 2 or features.shape[1] != FEATURE_DIM:
        raise ConfigError(f"features must have shape (T, {FEATURE_DIM}), got {tuple(features.shape)}")
    yaw0_t = torch.as_tensor(yaw0, dtype=features.dtype, device=features.device)
    yaw_vel = features[:, 0]
    yaw = yaw0_t + torch.cat((yaw_vel.new_zeros(1), torch.cumsum(yaw_vel[:-1], 0)))
    sc = torch.stack((torch.sin(yaw), torch.cos(yaw)), dim=-1)
    v = features[:, SL_ROOT_VEL]
    v3 = torch.stack((v[:, 0], torch.zeros_like(v[:, 0]), v[:, 1]), dim=-1)
    step = rotate_from_heading(v3, sc)[:, [0, 2]]
    xz0 = torch.as_tensor(root_xz0, dtype=features.dtype, device=features.device).reshape(1, 2)
    root_xz = xz0 + torch.cat((step.new_zeros(1, 2), torch.cumsum(step[:-1], 0)))
    local = rotate_from_heading(features[:, SL_LOCAL].reshape(-1, 21, 3), sc[:, None])
    offset = torch.stack((root_xz[:, 0], torch.zeros_like(root_xz[:, 0]), root_xz[:, 1]), dim=-1)
    pelvis = torch.cat((root_xz[:, :1], features[:, SL_ROOT_Y], root_xz[:, 1:]), dim=-1)
    return torch.cat((pelvis[:, None], local + offset[:, None]), dim=1)


def foot_steps(features: Tensor) -> Tensor:
    """(..., T, 137) features -> (..., T-1, 4, 3) displacement of the four foot joints from frame t to t+1, in the
    heading frame of t, as `features_to_joints` decodes them: the root's step plus the change of the pelvis-relative
    position, turned by the yaw velocity. Frame-local (no integration), so it is cheap to use as a training loss."""
    feet = [j - 1 for j in FOOT_JOINTS]  # the local block starts at joint 1
    local = features[..., SL_LOCAL].unflatten(-1, (21, 3))[..., feet, :]
    yaw = features[..., :-1, 0:1]
    sc = torch.cat((torch.sin(yaw), torch.cos(yaw)), dim=-1)[..., None, :]
    nxt = rotate_from_heading(local[..., 1:, :, :], sc)
    rv = features[..., :-1, SL_ROOT_VEL]
    root = torch.stack((rv[..., 0], torch.zeros_like(rv[..., 0]), rv[..., 1]), dim=-1)[..., None, :]
    return root + nxt - local[..., :-1, :, :]


def initial_pose(joints: Tensor) -> tuple[Tensor, Tensor]:
    """Yaw (radians) and pelvis (x, z) of frame 0, to pass to `features_to_joints` for an exact round trip."""
    sc = heading_vectors(joints[:1])[0]
    return torch.atan2(sc[0], sc[1]), joints[0, 0, [0, 2]]


def mirror_joints(joints: Tensor) -> Tensor:
    """Reflect a motion left/right: x -> -x and every left joint swapped with its right twin. (..., 22, 3)."""
    out = joints[..., list(MIRROR), :]
    return out * out.new_tensor([-1.0, 1.0, 1.0])


def resample_to_fps(joints: Tensor, fps: float, target_fps: float = PRIOR_FPS) -> Tensor:
    """Linear interpolation in time from `fps` to `target_fps`, differentiable w.r.t. `joints` (T, ...).

    Output frame k is at time k / target_fps, for every k with k / target_fps <= (T - 1) / fps.
    """
    if not fps > 0 or not target_fps > 0:
        raise ConfigError(f"fps must be positive, got fps={fps}, target_fps={target_fps}")
    T = joints.shape[0]
    if T < 1:
        raise ConfigError("cannot resample an empty motion")
    if abs(fps - target_fps) < 1e-9:
        return joints
    n_out = int(torch.floor(torch.tensor((T - 1) * target_fps / fps + 1e-9)).item()) + 1
    pos = torch.arange(n_out, dtype=torch.float64) * (fps / target_fps)
    i0 = pos.floor().long().clamp(0, T - 1)
    i1 = (i0 + 1).clamp(max=T - 1)
    w = (pos - i0.to(torch.float64)).to(joints.dtype).to(joints.device)
    w = w.reshape((-1,) + (1,) * (joints.ndim - 1))
    return joints[i0] * (1 - w) + joints[i1] * w

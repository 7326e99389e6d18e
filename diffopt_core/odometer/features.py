"""Odometer inputs and targets from canonical joints (T, 22, 3): +Y up, metres, ODOMETER_FPS.

Inputs (126 per frame) are camera-independent and translation-free: the 21 non-root joints relative to the
pelvis (all three axes: the floor is unknown at fit time) rotated into the heading frame of the frame, and their
centred-difference velocities (m/s) in the same frame. Targets (8 per frame):

  [0:4]  contact of left ankle, left toe, right ankle, right toe (1 = planted: slow and near the floor)
  [4:6]  pelvis planar velocity (x, z) in the heading frame, m/s
  [6]    pelvis height above the floor, m
  [7]    yaw rate about +Y, rad/s
"""

from __future__ import annotations

import torch
from torch import Tensor

from diffopt_core.body.canonical import FOOT_JOINTS
from diffopt_core.prior.features import heading_vectors, rotate_to_heading

ODOMETER_FPS = 20.0
INPUT_DIM = 126
TARGET_DIM = 8
SL_CONTACT = slice(0, 4)
SL_VEL = slice(4, 6)
SL_HEIGHT = slice(6, 7)
SL_YAW = slice(7, 8)
CONTACT_SPEED_MS = 0.4
"""A foot point moving slower than this (m/s)..."""
CONTACT_HEIGHT_M = 0.05
"""...and within this of its planted height counts as in contact."""


def centred_difference(x: Tensor) -> Tensor:
    """d/dt along axis 0 in units per frame: centred inside, one-sided at the ends (T >= 2)."""
    d = torch.empty_like(x)
    d[1:-1] = 0.5 * (x[2:] - x[:-2])
    d[0] = x[1] - x[0]
    d[-1] = x[-1] - x[-2]
    return d


def local_inputs(joints: Tensor, fps: float = ODOMETER_FPS) -> Tensor:
    """(T, 22, 3) joints in any gravity-aligned world (translation ignored) -> (T, 126)."""
    sc = heading_vectors(joints)[:, None]
    rel = joints[:, 1:] - joints[:, :1]
    pos = rotate_to_heading(rel, sc)
    vel = rotate_to_heading(centred_difference(rel) * fps, sc)
    return torch.cat((pos.reshape(-1, 63), vel.reshape(-1, 63)), dim=-1)


def heading_angles(joints: Tensor) -> Tensor:
    """(T,) unwrapped heading yaw, radians (0 = facing +Z)."""
    sc = heading_vectors(joints)
    yaw = torch.atan2(sc[:, 0], sc[:, 1])
    step = torch.remainder(yaw[1:] - yaw[:-1] + torch.pi, 2 * torch.pi) - torch.pi
    return torch.cat((yaw[:1], yaw[0] + torch.cumsum(step, 0)))


def contact_labels(joints: Tensor, fps: float, planted_height: Tensor) -> Tensor:
    """(T, 4) hard contacts of the foot points; `planted_height` (4,) is each point's height when flat on the floor."""
    feet = joints[:, list(FOOT_JOINTS)]
    speed = centred_difference(feet).norm(dim=-1) * fps
    near = feet[..., 1] - planted_height < CONTACT_HEIGHT_M
    return ((speed < CONTACT_SPEED_MS) & near).to(joints.dtype)


def targets(joints: Tensor, fps: float = ODOMETER_FPS, planted_height: Tensor | None = None) -> Tensor:
    """(T, 22, 3) joints with the floor at y = 0 -> (T, 8) targets (see the module docstring).

    `planted_height` defaults to each foot point's 5th-percentile height in the clip.
    """
    if planted_height is None:
        planted_height = torch.quantile(joints[:, list(FOOT_JOINTS), 1], 0.05, dim=0)
    sc = heading_vectors(joints)
    v = centred_difference(joints[:, 0]) * fps
    v_head = rotate_to_heading(v, sc)[:, [0, 2]]
    yaw_rate = centred_difference(heading_angles(joints)[:, None]) * fps
    return torch.cat((contact_labels(joints, fps, planted_height), v_head, joints[:, 0, 1:2], yaw_rate), dim=-1)

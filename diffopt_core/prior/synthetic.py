"""Procedural walking motions on the canonical 22 joints (+Y up, metres, body faces +Z, left is +X).

Used by tests and benchmarks that must run without the mocap archive; not training data.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from diffopt_core.body.canonical import JOINT_INDEX, PARENTS

REST_JOINTS = torch.tensor([
    [0.0, 0.93, 0.0], [0.09, 0.86, 0.0], [-0.09, 0.86, 0.0], [0.0, 1.03, 0.0], [0.10, 0.48, 0.01],
    [-0.10, 0.48, 0.01], [0.0, 1.16, 0.0], [0.10, 0.08, -0.02], [-0.10, 0.08, -0.02], [0.0, 1.22, 0.0],
    [0.10, 0.02, 0.12], [-0.10, 0.02, 0.12], [0.0, 1.45, 0.0], [0.08, 1.38, 0.0], [-0.08, 1.38, 0.0],
    [0.0, 1.60, 0.03], [0.18, 1.38, 0.0], [-0.18, 1.38, 0.0], [0.20, 1.10, -0.01], [-0.20, 1.10, -0.01],
    [0.20, 0.85, 0.02], [-0.20, 0.85, 0.02]])
"""(22, 3) an adult rest skeleton, feet on y ~ 0."""


def _rx(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack((o, z, z, z, c, -s, z, s, c), -1).reshape(a.shape + (3, 3))


def _ry(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack((c, z, s, z, o, z, -s, z, c), -1).reshape(a.shape + (3, 3))


def walking_motion(frames: int, fps: float = 20.0, speed: float = 1.2, turn_rate: float = 0.3,
                   yaw0: float = 0.0, cadence_hz: float = 0.9, dtype: torch.dtype = torch.float32) -> Tensor:
    """(frames, 22, 3) a person walking at `speed` m/s, turning at `turn_rate` rad/s, starting with heading yaw0."""
    t = torch.arange(frames, dtype=torch.float64) / fps
    phase = 2 * math.pi * cadence_hz * t
    swing = 0.45 * torch.sin(phase)
    yaw = yaw0 + turn_rate * t
    # heading velocity integrated exactly for a constant turn rate
    if abs(turn_rate) > 1e-9:
        x = speed / turn_rate * (torch.cos(torch.tensor(yaw0, dtype=torch.float64)) - torch.cos(yaw))
        z = speed / turn_rate * (torch.sin(yaw) - math.sin(yaw0))
    else:
        x, z = speed * t * math.sin(yaw0), speed * t * math.cos(yaw0)
    local = torch.eye(3, dtype=torch.float64).repeat(frames, 22, 1, 1)
    local[:, 0] = _ry(yaw)
    local[:, JOINT_INDEX["left_hip"]] = _rx(-swing)
    local[:, JOINT_INDEX["right_hip"]] = _rx(swing)
    local[:, JOINT_INDEX["left_knee"]] = _rx(0.6 * torch.relu(torch.sin(phase + 1.2)))
    local[:, JOINT_INDEX["right_knee"]] = _rx(0.6 * torch.relu(torch.sin(phase + 1.2 + math.pi)))
    local[:, JOINT_INDEX["left_shoulder"]] = _rx(0.5 * swing)
    local[:, JOINT_INDEX["right_shoulder"]] = _rx(-0.5 * swing)
    rest = REST_JOINTS.to(torch.float64)
    root = torch.stack((x, rest[0, 1] + 0.02 * torch.cos(2 * phase), z), -1)
    glob = [local[:, 0]]
    pos = [root]
    for j in range(1, 22):
        p = PARENTS[j]
        pos.append(pos[p] + (glob[p] @ (rest[j] - rest[p]))[..., :])
        glob.append(glob[p] @ local[:, j])
    return torch.stack(pos, 1).to(dtype)

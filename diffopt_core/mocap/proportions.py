"""Optional uniform skeleton: give retargeted motion the canonical body's bone lengths (HumanML3D's approach).

Every bone keeps its per-frame direction from the source and takes the rest length of the target skeleton;
joints are rebuilt from the pelvis down the canonical tree. The pelvis trajectory (all three axes) is scaled by
the ratio of target to source leg length (hip-knee-ankle, median over frames), so stride and pelvis height stay
in proportion to the new legs. Metres, +Y up; the caller re-places the floor afterwards.
"""

from __future__ import annotations

import numpy as np

from diffopt_core.body.canonical import JOINT_INDEX as J
from diffopt_core.body.canonical import PARENTS
from diffopt_core.errors import ConfigError


def _leg_length(x: np.ndarray) -> float:
    thigh = np.linalg.norm(x[..., J["left_knee"], :] - x[..., J["left_hip"], :], axis=-1)
    shin = np.linalg.norm(x[..., J["left_ankle"], :] - x[..., J["left_knee"], :], axis=-1)
    return float(np.median(thigh + shin))


def to_target_proportions(joints: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """(T, 22, 3) joints -> (T, 22, 3) with the bone lengths of `rest` (22, 3) and the source bone directions."""
    if joints.shape[1:] != (22, 3) or rest.shape != (22, 3):
        raise ConfigError(f"need (T, 22, 3) joints and (22, 3) rest joints, got {joints.shape} and {rest.shape}")
    out = np.empty_like(joints)
    out[:, 0] = joints[:, 0] * (_leg_length(rest) / max(_leg_length(joints), 1e-6))
    for j in range(1, 22):
        p = PARENTS[j]
        d = joints[:, j] - joints[:, p]
        u = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out[:, j] = out[:, p] + np.linalg.norm(rest[j] - rest[p]) * u
    return out

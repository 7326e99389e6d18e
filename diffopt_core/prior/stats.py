"""Motion statistics used to judge prior samples: foot skating, bone-length variation, joint speeds.

Motions are (T, 22, 3) canonical joints, +Y up, metres, at `fps`. The floor of a motion is taken as the 2nd
percentile of its foot-joint heights, so a motion floating above y = 0 is not penalised twice.
"""

from __future__ import annotations

import numpy as np

from diffopt_core.body.canonical import FOOT_JOINTS, PARENTS

CONTACT_HEIGHT = 0.05
"""A foot joint within this height (m) above the motion's floor counts as on the ground."""
SKATE_SPEED = 0.2
"""Horizontal speed (m/s) above which a grounded foot joint counts as skating."""
MOVING_SPEED = 0.5
"""Mean horizontal pelvis speed (m/s) from which a motion counts as travelling: a set of motions that stand still
more often skates less for that reason alone, so the skating share is also reported over these motions only."""


def foot_skating(joints: np.ndarray, fps: float) -> tuple[float, float]:
    """(mean horizontal speed of grounded foot joints in m/s, fraction of grounded foot frames that skate)."""
    feet = joints[:, list(FOOT_JOINTS)]
    floor = np.percentile(feet[..., 1], 2)
    grounded = (feet[:-1, :, 1] - floor < CONTACT_HEIGHT) & (feet[1:, :, 1] - floor < CONTACT_HEIGHT)
    speed = np.linalg.norm(feet[1:, :, [0, 2]] - feet[:-1, :, [0, 2]], axis=-1) * fps
    if not grounded.any():
        return float("nan"), float("nan")
    return float(speed[grounded].mean()), float((speed[grounded] > SKATE_SPEED).mean())


def bone_length_cv(joints: np.ndarray) -> float:
    """Mean over bones of std(length) / mean(length) over time (0 for a rigid skeleton)."""
    child = np.arange(1, 22)
    parent = np.array(PARENTS[1:])
    lengths = np.linalg.norm(joints[:, child] - joints[:, parent], axis=-1)  # (T, 21)
    return float((lengths.std(0) / np.maximum(lengths.mean(0), 1e-6)).mean())


def joint_speeds(joints: np.ndarray, fps: float) -> np.ndarray:
    """(T-1) * 22 per-frame joint speeds in m/s."""
    return (np.linalg.norm(joints[1:] - joints[:-1], axis=-1) * fps).ravel()


def pelvis_speed(joints: np.ndarray, fps: float) -> float:
    """Mean horizontal speed of the pelvis (m/s)."""
    return float(np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1).mean() * fps)


def summarise(motions: list[np.ndarray], fps: float) -> dict[str, float]:
    """Statistics pooled over a set of motions."""
    skate = np.array([foot_skating(m, fps) for m in motions])
    speeds = np.concatenate([joint_speeds(m, fps) for m in motions])
    pelvis = np.array([pelvis_speed(m, fps) for m in motions])
    moving = pelvis >= MOVING_SPEED
    return {
        "n": len(motions),
        "foot_skate_speed_m_s": float(np.nanmean(skate[:, 0])),
        "foot_skate_ratio": float(np.nanmean(skate[:, 1])),
        "moving_share": float(moving.mean()),
        "foot_skate_ratio_moving": float(np.nanmean(skate[moving, 1])) if moving.any() else float("nan"),
        "pelvis_speed_m_s": float(pelvis.mean()),
        "bone_length_cv": float(np.mean([bone_length_cv(m) for m in motions])),
        "joint_speed_p50_m_s": float(np.percentile(speeds, 50)),
        "joint_speed_p90_m_s": float(np.percentile(speeds, 90)),
        "joint_speed_p99_m_s": float(np.percentile(speeds, 99)),
        "root_height_m": float(np.mean([m[:, 0, 1].mean() for m in motions])),
    }

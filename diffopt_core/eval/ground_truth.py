"""Ground-truth motion of a benchmark scenario: a mocap clip carried onto the canonical body.

The clip's canonical joints (from `diffopt_core.mocap`) fix the bone lengths; the canonical body's shape is
fitted to them (`body.shape_fit.fit_shape`: plain least squares on the 21 rest bone lengths), then
`body.ik.joints_to_local_rotmats` gives local rotations on that skeleton and forward kinematics gives the
ground-truth joints. The ground truth is therefore exactly representable by the fit, and two residuals say how far
it is from the raw mocap: the bone-length residual of the shape fit and the FK residual (the joint distance between
FK and the mocap joints; the floor below which no method's MPJPE against the raw mocap could go).
World: +Y up, metres, the clip's floor at y = 0. Local rotations: [:, 0] is `R_world_from_pelvis`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from diffopt_core.body.canonical import NUM_JOINTS, PARENTS
from diffopt_core.body.ik import joints_to_local_rotmats
from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.body.shape_fit import fit_shape
from diffopt_core.eval.alignment import EvalInputError

BONE_CHILDREN = [c for c in range(NUM_JOINTS) if PARENTS[c] >= 0]
BONE_PARENTS = [PARENTS[c] for c in BONE_CHILDREN]
"""Each bone of the canonical skeleton as (BONE_CHILDREN[i], BONE_PARENTS[i]): child joint and parent joint."""


@dataclass
class MocapClip:
    """Canonical 22 joints of one clip: (T, 22, 3) metres, +Y up, at `fps`."""

    name: str
    fps: float
    joints: np.ndarray


@dataclass
class GroundTruth:
    """The ground-truth body and motion of a scenario (world +Y up, metres)."""

    clip: str
    start: int
    fps: float
    body_shape: np.ndarray  # (S,)
    rest_joints: np.ndarray  # (22, 3)
    local_rotmats: np.ndarray  # (T, 22, 3, 3), [:, 0] = R_world_from_pelvis
    root_trans: np.ndarray  # (T, 3)
    joints_world: np.ndarray  # (T, 22, 3)
    global_rotmats: np.ndarray  # (T, 22, 3, 3)
    bone_residual_mm: float
    fk_residual_mm: float

    @property
    def num_frames(self) -> int:
        return int(self.joints_world.shape[0])


def resample(joints: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear resampling of (T, J, 3) joints from `fps_in` to `fps_out` over the same duration."""
    if abs(fps_in - fps_out) < 1e-9:
        return joints.copy()
    T = joints.shape[0]
    duration = (T - 1) / fps_in
    t_out = np.arange(int(np.floor(duration * fps_out + 1e-9)) + 1) / fps_out
    src = t_out * fps_in
    i0 = np.clip(np.floor(src).astype(int), 0, T - 1)
    i1 = np.clip(i0 + 1, 0, T - 1)
    w = (src - i0)[:, None, None]
    return (1 - w) * joints[i0] + w * joints[i1]


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """(T, 22, 3) -> (21,) median length of each canonical bone over the clip, metres."""
    return np.median(np.linalg.norm(joints[:, BONE_CHILDREN] - joints[:, BONE_PARENTS], axis=-1), axis=0)


def build_ground_truth(clip: MocapClip, fps: float, start: int = 0, num_frames: int | None = None,
                       body: CanonicalBody | None = None) -> GroundTruth:
    """Resample the clip to `fps`, take frames [start, start + num_frames), fit the shape and the rotations."""
    body = body or load_body()
    joints = resample(np.asarray(clip.joints, dtype=np.float64), clip.fps, fps)
    if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
        raise EvalInputError(f"{clip.name}: expected canonical joints (T, 22, 3), got {joints.shape}")
    end = joints.shape[0] if num_frames is None else start + num_frames
    if start < 0 or end > joints.shape[0] or end - start < 4:
        raise EvalInputError(f"{clip.name}: frames [{start}, {end}) are outside the clip's {joints.shape[0]} "
                             f"frames at {fps:g} fps (need at least 4)")
    joints = joints[start:end]
    found = fit_shape(bone_lengths(joints), body)
    shape, bone_res = found.shape, found.rms_mm
    rest = body.rest_joints(torch.from_numpy(shape))
    target = torch.from_numpy(joints)
    with torch.no_grad():
        local = joints_to_local_rotmats(target, rest)
        fk, G = body.forward_kinematics(local, target[:, 0], rest)
    fk_res = float((fk - target).norm(dim=-1).mean() * 1000.0)
    return GroundTruth(clip=clip.name, start=start, fps=fps, body_shape=shape, rest_joints=rest.numpy(),
                       local_rotmats=local.numpy(), root_trans=joints[:, 0].copy(), joints_world=fk.numpy(),
                       global_rotmats=G.numpy(), bone_residual_mm=bone_res, fk_residual_mm=fk_res)

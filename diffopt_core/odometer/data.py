"""Training and evaluation arrays for the odometer: mocap clips, clean and with the benchmark's pose corruption.

A noisy copy of a clip is made the way the benchmark corrupts a regressor's output: the clip's joints go through
IK to local rotations on a rest skeleton with the clip's own bone lengths, `eval.corruption.corrupt_pose`
perturbs them (per-frame, slow and constant joint noise, root noise, front/back flips; the camera is the
identity, so the root noise lands in the world), and FK gives the noisy joints. Inputs come from the noisy joints,
targets always from the clean ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from diffopt_core.body.canonical import PARENTS
from diffopt_core.body.ik import joints_to_local_rotmats
from diffopt_core.body.model import forward_kinematics, load_body
from diffopt_core.eval.corruption import corrupt_pose
from diffopt_core.eval.scenario_config import scenario_preset
from diffopt_core.odometer.features import ODOMETER_FPS, local_inputs, targets
from diffopt_core.prior.dataset import Clip, anchored_windows
from diffopt_core.prior.features import mirror_joints

NOISE_PRESETS = ("easy", "emdb-like", "hard")


def clip_rest_joints(joints: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
    """The canonical rest skeleton's bone directions with the clip's median bone lengths, (22, 3)."""
    parents = torch.tensor(PARENTS[1:])
    lengths = (joints[:, 1:] - joints[:, parents]).norm(dim=-1).median(0).values
    bones = rest[1:] - rest[parents]
    bones = bones / bones.norm(dim=-1, keepdim=True) * lengths[:, None]
    out = rest.clone()
    for j in range(1, len(PARENTS)):
        out[j] = out[PARENTS[j]] + bones[j - 1]
    return out


def corrupt_joints(joints: torch.Tensor, preset: str, rng: np.random.Generator,
                   fps: float = ODOMETER_FPS) -> torch.Tensor:
    """(T, 22, 3) clean joints -> joints as a per-frame regressor of the `preset` noise level would give them."""
    rest = clip_rest_joints(joints.double(), load_body().rest_joints())
    local = joints_to_local_rotmats(joints.double(), rest).numpy()
    T = local.shape[0]
    noisy = corrupt_pose(local, np.tile(np.eye(3), (T, 1, 1)), fps, scenario_preset(preset).pose, rng)
    out, _ = forward_kinematics(torch.from_numpy(noisy), joints[:, 0].double(), rest)
    return out.float()


@dataclass
class Arrays:
    """Concatenated per-frame inputs (N, 126) and targets (N, 8), with each segment's length."""

    inputs: np.ndarray
    targets: np.ndarray
    lengths: np.ndarray


def build_arrays(clips: list[Clip], noise: tuple[str | None, ...], mirror: bool, seed: int,
                 min_frames: int = 16) -> Arrays:
    """One segment per (clip, mirrored copy, noise level); None in `noise` means the clean input."""
    rng = np.random.default_rng(seed)
    xs, ys, lengths = [], [], []
    with torch.no_grad():
        for clip in clips:
            if len(clip.joints) < min_frames:
                continue
            base = torch.from_numpy(clip.joints)
            for j in (base, mirror_joints(base)) if mirror else (base,):
                y = targets(j)
                for level in noise:
                    src = j if level is None else corrupt_joints(j, level, rng)
                    xs.append(local_inputs(src).numpy())
                    ys.append(y.numpy())
                    lengths.append(len(j))
    return Arrays(np.concatenate(xs).astype(np.float32), np.concatenate(ys).astype(np.float32),
                  np.asarray(lengths))


def sample_windows(a: Arrays, rng: np.random.Generator, batch: int,
                   length: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """`batch` windows as one or two (inputs, targets) groups of equal-length windows (`anchored_windows`: every
    frame alike). Requiring `length` frames of every segment, as this did before, left every clip shorter than
    4.8 s out of training, and with them every run faster than 2 m/s."""
    return [(torch.from_numpy(a.inputs[idx]), torch.from_numpy(a.targets[idx]))
            for idx in anchored_windows(a.lengths, rng, batch, length)]

"""Unconditional samples from the prior, decoded to canonical joints (+Y up, metres, 20 fps).

Each sample starts with its pelvis above the origin, facing +Z. Written as NPZ: `joints` (N, T, 22, 3) float32,
`fps`, `joint_names`, `parents`, `ddim_steps`, `seed`, `prior_name`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from diffopt_core.body.canonical import JOINT_NAMES, PARENTS
from diffopt_core.errors import ConfigError
from diffopt_core.prior.checkpoint import PriorModel
from diffopt_core.prior.features import FEATURE_DIM, PRIOR_FPS, features_to_joints

MAX_SAMPLE_FRAMES = 20 * 60 * 10
"""Longest sample (10 minutes at 20 fps)."""


def sample_features(model: PriorModel, num: int, frames: int, ddim_steps: int, generator: torch.Generator,
                    window: int | None = None) -> torch.Tensor:
    """(num, frames, 137) normalised features; motions longer than `window` are chained windows overlapping by
    half a window, each continuing the previous one (inpainting of the overlap)."""
    window = min(window or model.meta.get("window", model.denoiser.config.max_frames),
                 model.denoiser.config.max_frames)
    if frames <= window:
        return model.diffusion.sample(model.denoiser, (num, frames, FEATURE_DIM), ddim_steps, generator)
    overlap = window // 2
    out = model.diffusion.sample(model.denoiser, (num, window, FEATURE_DIM), ddim_steps, generator)
    while out.shape[1] < frames:
        prefix = out[:, -overlap:]
        nxt = model.diffusion.sample(model.denoiser, (num, window, FEATURE_DIM), ddim_steps, generator, prefix)
        out = torch.cat((out, nxt[:, overlap:]), dim=1)
    return out[:, :frames]


def sample_motions(model: PriorModel, num: int, frames: int, ddim_steps: int = 50, seed: int = 0,
                   batch: int = 16, window: int | None = None) -> np.ndarray:
    """(num, frames, 22, 3) joints decoded from DDIM samples of `frames` feature frames (any length)."""
    if not 2 <= frames <= MAX_SAMPLE_FRAMES:
        raise ConfigError(f"frames must be in [2, {MAX_SAMPLE_FRAMES}], got {frames}")
    if num < 1 or not 1 <= ddim_steps <= 1000:
        raise ConfigError(f"need num >= 1 and 1 <= ddim_steps <= 1000, got num={num}, ddim_steps={ddim_steps}")
    g = torch.Generator().manual_seed(seed)
    out = []
    for start in range(0, num, batch):
        b = min(batch, num - start)
        feats = model.denormalise(sample_features(model, b, frames, ddim_steps, g, window))
        out.extend(features_to_joints(f).numpy() for f in feats)
    return np.stack(out).astype(np.float32)


def noise_motions(model: PriorModel, num: int, frames: int, seed: int = 0) -> np.ndarray:
    """The 'random-noise motion' baseline: N(0, 1) normalised features decoded exactly like samples."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn((num, frames, FEATURE_DIM), generator=g)
    return np.stack([features_to_joints(f).numpy() for f in model.denormalise(x)]).astype(np.float32)


def save_samples(path: str | Path, joints: np.ndarray, ddim_steps: int, seed: int, prior_name: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, joints=joints, fps=np.float64(PRIOR_FPS), joint_names=np.array(JOINT_NAMES),
             parents=np.array(PARENTS, dtype=np.int64), ddim_steps=np.int64(ddim_steps), seed=np.int64(seed),
             prior_name=np.array(prior_name))

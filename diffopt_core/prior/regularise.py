"""The prior as a regulariser: corrupt a clean motion, then optimise joint positions with SDS + a data term.

Motions are (T, 22, 3) canonical joints, +Y up, metres. Errors are reported in millimetres: MPJPE (mean joint
position error to the clean motion) and acceleration error (mean |second difference| error, mm / frame^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from diffopt_core.prior.interface import MotionPrior


@dataclass(frozen=True)
class CorruptionConfig:
    """How a clean motion is damaged."""

    joint_noise: float = 0.03
    """Std (m) of independent per-frame, per-joint Gaussian noise."""
    jitter: float = 0.02
    """Std (m) of a per-frame rigid offset of the whole body."""
    drift: float = 0.006
    """Std (m per frame) of a horizontal random walk added to the whole body (root / foot sliding drift)."""


@dataclass(frozen=True)
class RegulariseConfig:
    """The optimisation that cleans a corrupted motion."""

    iters: int = 150
    """Adam iterations on the joint positions."""
    lr: float = 0.003
    """Adam learning rate (m)."""
    data_sigma: float = 0.05
    """The data term is 0.5 * mean(((x - x_corrupt) / data_sigma)^2)."""
    sds_weight: float = 1.0
    """Weight of the SDS loss (0 turns the prior off: the result is the corrupted input)."""


def corrupt(clean: Tensor, cfg: CorruptionConfig, generator: torch.Generator) -> Tensor:
    """A corrupted copy of `clean` (T, 22, 3)."""
    T = clean.shape[0]
    noise = torch.randn(clean.shape, generator=generator, dtype=clean.dtype) * cfg.joint_noise
    jit = torch.randn((T, 1, 3), generator=generator, dtype=clean.dtype) * cfg.jitter
    steps = torch.randn((T, 1, 3), generator=generator, dtype=clean.dtype) * cfg.drift
    steps[..., 1] = 0
    drift = torch.cumsum(steps, 0)
    return clean + noise + jit + drift


def errors_mm(motion: Tensor, clean: Tensor) -> dict[str, float]:
    """MPJPE, pelvis-relative MPJPE and acceleration error of `motion` against `clean` (T, 22, 3), in mm."""
    mpjpe = (motion - clean).norm(dim=-1).mean()
    rel = ((motion - motion[:, :1]) - (clean - clean[:, :1])).norm(dim=-1)[:, 1:].mean()
    acc = lambda m: m[2:] - 2 * m[1:-1] + m[:-2]  # noqa: E731
    acc_err = (acc(motion) - acc(clean)).norm(dim=-1).mean()
    return {"mpjpe_mm": float(mpjpe) * 1000, "rel_mpjpe_mm": float(rel) * 1000, "accel_mm": float(acc_err) * 1000}


def regularise(corrupted: Tensor, prior: MotionPrior | None, fps: float, cfg: RegulariseConfig,
               generator: torch.Generator) -> Tensor:
    """Optimise joint positions from `corrupted` under SDS (`prior`) + the data term; returns (T, 22, 3)."""
    x = corrupted.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=cfg.lr)
    target = corrupted.detach()
    for _ in range(cfg.iters):
        loss = 0.5 * ((x - target) / cfg.data_sigma).pow(2).mean()
        if prior is not None and cfg.sds_weight > 0:
            loss = loss + cfg.sds_weight * prior.sds_loss(x, fps, generator)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return x.detach()


def gaussian_smooth(motion: Tensor, sigma_frames: float) -> Tensor:
    """Non-learned baseline: Gaussian filter along time (edge-replicated), (T, 22, 3)."""
    r = max(1, int(3 * sigma_frames))
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=motion.dtype) / sigma_frames) ** 2)
    k = k / k.sum()
    T = motion.shape[0]
    idx = (torch.arange(T)[:, None] + torch.arange(-r, r + 1)[None]).clamp(0, T - 1)
    return (motion[idx] * k[None, :, None, None]).sum(1)


def experiment(clips: list[np.ndarray], prior: MotionPrior, fps: float, corruption: CorruptionConfig,
               cfg: RegulariseConfig, seed: int = 0) -> dict[str, float]:
    """Mean errors over clips: corrupted input, SDS-regularised, and a Gaussian-smoothing baseline."""
    rows: dict[str, list[float]] = {}
    for i, c in enumerate(clips):
        g = torch.Generator().manual_seed(seed + i)
        clean = torch.from_numpy(np.asarray(c, dtype=np.float32))
        bad = corrupt(clean, corruption, g)
        fixed = regularise(bad, prior, fps, cfg, g)
        for tag, m in (("corrupted", bad), ("sds", fixed), ("smooth", gaussian_smooth(bad, 2.0))):
            for k, v in errors_mm(m, clean).items():
                rows.setdefault(f"{tag}_{k}", []).append(v)
    return {k: float(np.mean(v)) for k, v in rows.items()}

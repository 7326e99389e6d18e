"""`diffopt prior eval`: the model card's numbers, computed from a checkpoint and the mocap archive.

Three reports, all on the checkpoint's held-out clips (never trained on): validation x0-MSE at several t against
the same network untrained; sample statistics vs held-out real windows vs random-noise motion; and the
regulariser experiment (corrupt, optimise with SDS + data term, error to the clean clip), 1-step and multi-step.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from diffopt_core.errors import ConfigError
from diffopt_core.prior.checkpoint import PriorModel
from diffopt_core.prior.dataset import WindowSampler, clip_features, load_clips
from diffopt_core.prior.denoiser import Denoiser
from diffopt_core.prior.regularise import CorruptionConfig, RegulariseConfig, experiment
from diffopt_core.prior.sample import noise_motions, sample_motions
from diffopt_core.prior.sds import DiffusionPrior, SDSConfig
from diffopt_core.prior.stats import summarise
from diffopt_core.prior.train import VAL_T, validation_errors, validation_loss


def held_out_clips(model: PriorModel, data: str | Path) -> list[np.ndarray]:
    """Joints of the checkpoint's held-out clips found in the archive."""
    names = set(model.held_out)
    clips = [c.joints for c in load_clips(data) if c.name in names]
    if not clips:
        raise ConfigError(f"none of the checkpoint's {len(names)} held-out clips is in {data}")
    return clips


def val_report(model: PriorModel, clips: list[np.ndarray], window: int, num: int = 128,
               seed: int = 0) -> dict[str, dict[int, float]]:
    """x0-MSE at VAL_T of the trained network and of the same architecture freshly initialised (seed 0), and the
    trained network's foot-step error (`train.foot_step_loss`: how far its planted feet slide, in 0.2 m/s units)."""
    from diffopt_core.prior.dataset import Clip
    feats = clip_features([Clip("h", "", "", c) for c in clips], mirror=False)
    sampler = WindowSampler(feats, model.mean.numpy(), model.std.numpy())
    windows = sampler.sample(np.random.default_rng(seed), num, window)
    torch.manual_seed(0)
    untrained = Denoiser(model.denoiser.config).eval()
    trained, foot_step = validation_errors(model.denoiser, model.diffusion, windows, VAL_T, (model.mean, model.std))
    return {"trained": trained, "untrained": validation_loss(untrained, model.diffusion, windows, VAL_T),
            "trained_foot_step": foot_step}


def windows_of(clips: list[np.ndarray], frames: int, num: int, seed: int = 0) -> list[np.ndarray]:
    """Up to `num` random real windows of `frames` frames from distinct positions of the clips."""
    rng = np.random.default_rng(seed)
    long = [c for c in clips if len(c) >= frames]
    if not long:
        raise ConfigError(f"no held-out clip has {frames} frames")
    out = []
    for _ in range(num):
        c = long[rng.integers(len(long))]
        s = rng.integers(0, len(c) - frames + 1)
        out.append(c[s:s + frames])
    return out


def sample_report(model: PriorModel, clips: list[np.ndarray], num: int, frames: int,
                  ddim_steps: int) -> dict[str, dict[str, float]]:
    fps = 20.0
    return {
        "samples": summarise(list(sample_motions(model, num, frames, ddim_steps)), fps),
        "held_out_real": summarise(windows_of(clips, frames, num), fps),
        "random_noise": summarise(list(noise_motions(model, num, frames)), fps),
    }


def regulariser_report(model: PriorModel, clips: list[np.ndarray], num: int, frames: int, sds: SDSConfig,
                       reg: RegulariseConfig, multi_steps: int,
                       corruption: CorruptionConfig = CorruptionConfig()) -> dict[str, Any]:
    real = windows_of(clips, frames, num, seed=1)
    one = experiment(real, DiffusionPrior(model, sds), 20.0, corruption, reg)
    multi = experiment(real, DiffusionPrior(model, replace(sds, ddim_steps=multi_steps)), 20.0, corruption, reg)
    return {"corruption": corruption.__dict__, "regularise": reg.__dict__, "sds": sds.__dict__,
            "multi_steps": multi_steps, "one_step": one, "multi_step": multi}

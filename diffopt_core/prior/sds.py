"""Score distillation with the trained x0 denoiser (paper Eq. 3; method.md "SDS"): the core's `MotionPrior`.

The motion (T, 22, 3), +Y-up world, metres, at any fps, is resampled to 20 fps, turned into normalised features
(T20-1, 137), cut into random windows, noised to x_t at t in [t_min, t_max], denoised without gradient to
x0_hat (one call, or a few DDIM steps), and scored by 0.5 * w(t) * ||x - stopgrad(x0_hat)||^2, averaged over
windows, frames and features. Its gradient w.r.t. x is w(t) (x - x0_hat) / N.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import torch
from torch import Tensor

from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import DEFAULT_PRIOR, check_prior, prior_path
from diffopt_core.prior.checkpoint import PriorModel, load_checkpoint
from diffopt_core.prior.features import (FEATURE_DIM, SL_CONTACT, SL_LOCAL, SL_ROOT_VEL, SL_ROOT_Y, SL_VEL, SL_YAW,
                                         joints_to_features, resample_to_fps)

DEFAULT_CHECKPOINT = prior_path(DEFAULT_PRIOR)
WEIGHTINGS = ("constant", "sigma")
SCHEDULES = ("uniform", "anneal")
FEATURE_BLOCKS: dict[str, tuple[slice, ...]] = {
    "root": (SL_YAW, SL_ROOT_VEL, SL_ROOT_Y),
    "local": (SL_LOCAL,),
    "velocity": (SL_VEL,),
    "contact": (SL_CONTACT,),
}
"""Named groups of the 137 features (`prior.features`): root yaw rate, planar velocity and height; joint positions
relative to the pelvis; joint velocities; foot contacts."""


@dataclass(frozen=True)
class SDSConfig:
    """How the SDS loss samples windows, timesteps and its x0 target."""

    t_min: int = 500
    """Smallest diffusion step drawn (0..999); 500-950 measured best in benchmarks/prior_sds_sweep.py."""
    t_max: int = 950
    """Largest diffusion step drawn (inclusive)."""
    weighting: str = "constant"
    """w(t): 'constant' (1) or 'sigma' (sqrt(1 - alpha_bar_t), down-weights small t)."""
    window: int | None = None
    """Window length in frames at 20 fps; None = the window the checkpoint was trained on. Shorter motions use
    all their frames."""
    windows_per_step: int = 2
    """Windows (each with its own t and noise) per loss evaluation."""
    ddim_steps: int = 1
    """Denoiser calls for the x0 target: 1 = one-step SDS; n > 1 = n-step DDIM from x_t down to t = 0 (COIN)."""
    schedule: str = "uniform"
    """'uniform': t uniform in [t_min, t_max] at every step; 'anneal': t uniform in a band of `anneal_band` steps
    whose centre falls linearly from t_max to t_min as the caller's `progress` goes from 0 to 1 (coarse structure
    first, detail last, as in DreamTime and HiFA)."""
    anneal_band: int = 100
    blocks: tuple[str, ...] = tuple(FEATURE_BLOCKS)
    """Which feature blocks (`FEATURE_BLOCKS`) carry the gradient; the others are zeroed, so a kept feature's gradient
    is the same whatever else is dropped."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "blocks", tuple(self.blocks))
        if not self.blocks or any(b not in FEATURE_BLOCKS for b in self.blocks):
            raise ConfigError(f"blocks must be a non-empty subset of {tuple(FEATURE_BLOCKS)}, got {self.blocks!r}")
        if not 0 <= self.t_min <= self.t_max <= 999:
            raise ConfigError(f"need 0 <= t_min <= t_max <= 999, got t_min={self.t_min}, t_max={self.t_max}")
        if self.weighting not in WEIGHTINGS:
            raise ConfigError(f"weighting must be one of {WEIGHTINGS}, got {self.weighting!r}")
        if self.schedule not in SCHEDULES or self.anneal_band < 0:
            raise ConfigError(f"schedule must be one of {SCHEDULES} and anneal_band >= 0, got {self.schedule!r}, "
                              f"{self.anneal_band}")
        if (self.window is not None and self.window < 2) or self.windows_per_step < 1 or self.ddim_steps < 1:
            raise ConfigError("window must be >= 2, windows_per_step >= 1 and ddim_steps >= 1")


class DiffusionPrior:
    """A trained motion diffusion model used as an SDS prior; implements `prior.interface.MotionPrior`."""

    def __init__(self, model: PriorModel, config: SDSConfig | None = None, name: str | None = None) -> None:
        self.model = model
        self.config = config or SDSConfig()
        self._mask = None if set(self.config.blocks) == set(FEATURE_BLOCKS) else feature_mask(self.config.blocks)
        groups = "+".join(model.meta.get("groups", [])) or "unknown-data"
        self.name = name or f"diffopt-mdm-pos137-{groups}"

    def with_config(self, config: SDSConfig) -> DiffusionPrior:
        return DiffusionPrior(self.model, config, self.name)

    def _denoise(self, x_t: Tensor, t: Tensor) -> Tensor:
        return self.model.denoiser(x_t, t)

    def normalised_features(self, joints_world: Tensor, fps: float) -> Tensor:
        """(T, 22, 3) at `fps` -> (T20 - 1, 137) normalised features at 20 fps, differentiable."""
        j20 = resample_to_fps(joints_world, fps)
        if j20.shape[0] < 3:
            raise ConfigError(f"motion too short for the prior: {joints_world.shape[0]} frames at {fps} fps gives "
                              f"{j20.shape[0]} frames at 20 fps, need at least 3")
        feats = joints_to_features(j20)
        mean, std = self.model.mean.to(feats), self.model.std.to(feats)
        return (feats - mean) / std

    def timestep_range(self, progress: float | None) -> tuple[int, int]:
        """The [lo, hi] that t is drawn from at `progress` (0..1 through the optimisation; None: not known)."""
        cfg = self.config
        if cfg.schedule == "uniform" or progress is None:
            return cfg.t_min, cfg.t_max
        centre = cfg.t_max - (cfg.t_max - cfg.t_min) * min(max(progress, 0.0), 1.0)
        lo = max(cfg.t_min, round(centre - cfg.anneal_band / 2))
        return lo, min(cfg.t_max, max(lo, round(centre + cfg.anneal_band / 2)))

    def sds_loss(self, joints_world: Tensor, fps: float, generator: torch.Generator,
                 progress: float | None = None) -> Tensor:
        """Scalar SDS loss; see the module docstring. Randomness comes only from `generator` (a CPU generator).
        `progress` (0..1) places the timestep band under the 'anneal' schedule."""
        cfg = self.config
        x = self.normalised_features(joints_world, fps)
        n = x.shape[0]
        window = cfg.window or int(self.model.meta.get("window", self.model.denoiser.config.max_frames))
        L = min(window, self.model.denoiser.config.max_frames, n)
        K = cfg.windows_per_step
        starts = torch.randint(0, n - L + 1, (K,), generator=generator)
        t_lo, t_hi = self.timestep_range(progress)
        t = torch.randint(t_lo, t_hi + 1, (K,), generator=generator)
        noise = torch.randn((K, L, x.shape[1]), generator=generator)
        idx = starts[:, None] + torch.arange(L)[None]
        batch = x[idx.to(x.device)]  # (K, L, 137)
        denoiser = self.model.denoiser
        dev = next(denoiser.parameters()).device
        with torch.no_grad():
            x32 = batch.detach().to(dev, torch.float32)
            x_t = self.model.diffusion.q_sample(x32, t.to(dev), noise.to(dev))
            x0_hat = self.model.diffusion.ddim_x0(self._denoise, x_t, t.to(dev), cfg.ddim_steps)
            x0_hat = x0_hat.to(batch)
        if cfg.weighting == "sigma":
            w = self.model.diffusion.s[t].to(batch).reshape(K, 1, 1)
        else:
            w = torch.ones((K, 1, 1), dtype=batch.dtype, device=batch.device)
        residual = (batch - x0_hat).pow(2)
        if self._mask is not None:
            residual = residual * self._mask.to(residual)
        return 0.5 * (w * residual).mean()


def feature_mask(blocks: tuple[str, ...]) -> Tensor:
    """Boolean (137,) mask of the features in `blocks`."""
    mask = torch.zeros(FEATURE_DIM, dtype=torch.bool)
    for name in blocks:
        for sl in FEATURE_BLOCKS[name]:
            mask[sl] = True
    return mask


@lru_cache(maxsize=4)
def _load(path: str) -> PriorModel:
    return load_checkpoint(path)


def load_prior(path: str | Path, config: SDSConfig | None = None) -> DiffusionPrior:
    """A `DiffusionPrior` from a checkpoint file (the weights are cached per path)."""
    return DiffusionPrior(_load(str(Path(path).resolve())), config)


def load_default_prior(config: SDSConfig | None = None) -> DiffusionPrior | None:
    """The shipped default checkpoint (diffopt_core/prior/checkpoints/prior.pt), or None when it is absent."""
    return load_named_prior(DEFAULT_PRIOR, config)


def load_named_prior(name: str, config: SDSConfig | None = None) -> DiffusionPrior | None:
    """The shipped prior `name` (`jobspec.PRIORS`). The default may be absent (None: the fit runs without it and
    says so); any other name must be installed (ConfigError naming what is)."""
    check_prior(name)
    path = prior_path(name)
    return load_prior(path, config) if path.is_file() else None

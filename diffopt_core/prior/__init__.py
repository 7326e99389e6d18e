"""The motion diffusion prior: features, denoiser, training, sampling and the SDS loss (see MODEL_CARD.md)."""

from diffopt_core.prior.interface import MotionPrior
from diffopt_core.prior.sds import DiffusionPrior, SDSConfig, load_default_prior, load_named_prior, load_prior

__all__ = ["MotionPrior", "DiffusionPrior", "SDSConfig", "load_default_prior", "load_named_prior", "load_prior"]

"""The contract between the fit and a motion prior."""

from __future__ import annotations

from typing import Protocol

import torch
from torch import Tensor


class MotionPrior(Protocol):
    """A prior over global motion, used through score distillation (paper Eq. 3, method.md "SDS")."""

    name: str

    def sds_loss(self, joints_world: Tensor, fps: float, generator: torch.Generator,
                 progress: float | None = None) -> Tensor:
        """Scalar SDS loss on a motion.

        joints_world: (T, 22, 3) canonical joints in a +Y-up gravity-aligned world, metres, differentiable.
        fps: frame rate of `joints_world`; the prior resamples to its own rate.
        generator: the only source of randomness (timesteps, noise, window positions), for repeatable fits.
        progress: how far through its SDS steps the caller is (0..1), for a timestep schedule; None if unknown.
        The returned loss's gradient w.r.t. `joints_world` is w(t) (x - stopgrad(x0_hat)) through the feature map.
        """
        ...

"""Gaussian diffusion with the cosine schedule (Nichol & Dhariwal 2021) over 1000 steps, x0 parameterisation.

x_t = a_t x0 + s_t e with a_t = sqrt(alpha_bar_t), s_t = sqrt(1 - alpha_bar_t), t in 0..999 (t = 0 is the
least noisy step, not the clean data). Sampling is deterministic DDIM (eta = 0) on a subsequence of steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

NUM_STEPS = 1000

Model = Callable[[Tensor, Tensor], Tensor]


def cosine_alpha_bar(num_steps: int = NUM_STEPS, s: float = 0.008, max_beta: float = 0.999) -> Tensor:
    """(num_steps,) cumulative alpha_bar of the cosine schedule, float64, with betas clipped at `max_beta`."""
    f = lambda u: math.cos((u + s) / (1 + s) * math.pi / 2) ** 2  # noqa: E731
    betas = [min(1 - f((i + 1) / num_steps) / f(i / num_steps), max_beta) for i in range(num_steps)]
    return torch.cumprod(1 - torch.tensor(betas, dtype=torch.float64), 0)


class Diffusion:
    """Noise schedule plus forward noising, x0-loss and DDIM sampling."""

    def __init__(self, num_steps: int = NUM_STEPS) -> None:
        self.num_steps = num_steps
        ab = cosine_alpha_bar(num_steps)
        self.alpha_bar = ab.to(torch.float32)
        self.a = ab.sqrt().to(torch.float32)
        self.s = (1 - ab).sqrt().to(torch.float32)

    def coefs(self, t: Tensor, like: Tensor) -> tuple[Tensor, Tensor]:
        """a_t, s_t for integer steps t (B,), shaped to broadcast against `like` (B, ...)."""
        shape = (-1,) + (1,) * (like.ndim - 1)
        return (self.a.to(like.device)[t].reshape(shape).to(like.dtype),
                self.s.to(like.device)[t].reshape(shape).to(like.dtype))

    def q_sample(self, x0: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        a, s = self.coefs(t, x0)
        return a * x0 + s * noise

    def ddim_x0(self, model: Model, x_t: Tensor, t: Tensor, n_steps: int) -> Tensor:
        """x0 after `n_steps` denoiser calls: DDIM (eta = 0) from x_t at per-sample steps t (B,) down to step 0."""
        x0_hat = model(x_t, t)
        if n_steps <= 1:
            return x0_hat
        x = x_t
        fractions = torch.linspace(1.0, 0.0, n_steps)[1:]
        for frac in fractions:
            t_next = torch.round(t.to(torch.float32) * frac).long()
            a, s = self.coefs(t, x)
            eps = (x - a * x0_hat) / s
            a_n, s_n = self.coefs(t_next, x)
            x = a_n * x0_hat + s_n * eps
            t = t_next
            x0_hat = model(x, t)
        return x0_hat

    @torch.no_grad()
    def sample(self, model: Model, shape: tuple[int, int, int], steps: int, generator: torch.Generator,
               prefix: Tensor | None = None) -> Tensor:
        """Draw (B, L, D) normalised features from pure noise with `steps` DDIM steps.

        `prefix` (B, P, D), P < L, fixes the first P frames (inpainting by replacing the predicted x0 there at
        every step), which is how windows are chained into motions longer than the model's window.
        """
        x = torch.randn(shape, generator=generator)
        ts = torch.linspace(self.num_steps - 1, 0, steps).round().long()
        B = shape[0]
        P = 0 if prefix is None else prefix.shape[1]
        for i, t in enumerate(ts):
            tb = t.repeat(B)
            x0_hat = model(x, tb)
            if P:
                x0_hat[:, :P] = prefix
            if i + 1 == len(ts):
                return x0_hat
            a, s = self.coefs(tb, x)
            eps = (x - a * x0_hat) / s
            a_n, s_n = self.coefs(ts[i + 1].repeat(B), x)
            x = a_n * x0_hat + s_n * eps
        return x

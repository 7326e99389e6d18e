"""The unconditional x0-predicting denoiser: a transformer encoder over frames of normalised motion features.

Input x_t (B, L, D) and integer timesteps t (B,); output the predicted clean features x0_hat (B, L, D).
Frame order enters through a sinusoidal position encoding; the timestep through a sinusoidal embedding and a
small MLP, added to every frame token (MDM prepends it as a token instead; adding is cheaper at equal quality
for an unconditional model).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from diffopt_core.errors import ConfigError
from diffopt_core.prior.features import FEATURE_DIM


@dataclass(frozen=True)
class DenoiserConfig:
    """Size of the denoiser."""

    feature_dim: int = FEATURE_DIM
    """Features per frame (137 for the position-only HumanML3D layout)."""
    width: int = 192
    """Transformer model width."""
    layers: int = 4
    """Number of encoder layers."""
    heads: int = 4
    """Attention heads per layer."""
    ff_mult: int = 2
    """Feed-forward width as a multiple of `width`."""
    dropout: float = 0.0
    """Dropout inside the encoder during training (0: the data outnumber the steps we can afford; dropout also
    costs ~25% of a CPU step)."""
    max_frames: int = 196
    """Longest window (frames at 20 fps) the position encoding is built for."""

    def to_dict(self) -> dict[str, int | float]:
        return asdict(self)


def sinusoidal(positions: Tensor, dim: int) -> Tensor:
    """(N,) positions -> (N, dim) sin/cos embedding with geometric frequencies (Vaswani et al.)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=positions.device) / half)
    ang = positions.to(torch.float32)[:, None] * freqs[None]
    return torch.cat((torch.sin(ang), torch.cos(ang)), dim=-1)


class Denoiser(nn.Module):
    """Transformer encoder predicting x0 from (x_t, t)."""

    def __init__(self, config: DenoiserConfig) -> None:
        super().__init__()
        if config.width % config.heads:
            raise ConfigError(f"width {config.width} must be divisible by heads {config.heads}")
        self.config = config
        w = config.width
        self.inp = nn.Linear(config.feature_dim, w)
        self.time_mlp = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.register_buffer("pos", sinusoidal(torch.arange(config.max_frames), w), persistent=False)
        layer = nn.TransformerEncoderLayer(w, config.heads, w * config.ff_mult, config.dropout,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(w)
        self.out = nn.Linear(w, config.feature_dim)

    def forward(self, x_t: Tensor, t: Tensor) -> Tensor:
        """x_t (B, L, D) normalised noisy features, t (B,) integer steps -> x0_hat (B, L, D)."""
        B, L, D = x_t.shape
        if L > self.config.max_frames:
            raise ConfigError(f"window of {L} frames exceeds the denoiser's max_frames={self.config.max_frames}")
        if D != self.config.feature_dim:
            raise ConfigError(f"expected {self.config.feature_dim} features per frame, got {D}")
        temb = self.time_mlp(sinusoidal(t.reshape(B), self.config.width))
        h = self.inp(x_t) + self.pos[:L][None] + temb[:, None]
        return self.out(self.norm(self.encoder(h)))


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())

"""Prior checkpoints: a plain dict of tensors and JSON-able values, readable with torch.load(weights_only=True).

Keys: `format` ("diffopt-prior-1"), `denoiser` (DenoiserConfig as a dict), `state_dict` (float16 or float32),
`mean` / `std` (137,) float32 feature statistics, `held_out` (list of clip names never trained on), `meta` (dict:
training command, steps, wall time, data groups, validation losses).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from diffopt_core.io.checkpoint import load_blob, save_blob
from diffopt_core.prior.denoiser import Denoiser, DenoiserConfig
from diffopt_core.prior.diffusion import Diffusion

FORMAT = "diffopt-prior-1"


@dataclass
class PriorModel:
    """A trained (or untrained) denoiser with its feature normalisation and schedule; float32, eval mode."""

    denoiser: Denoiser
    mean: torch.Tensor
    std: torch.Tensor
    held_out: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    diffusion: Diffusion = field(default_factory=Diffusion)

    def normalise(self, feats: torch.Tensor) -> torch.Tensor:
        return (feats - self.mean) / self.std

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean


def save_checkpoint(path: str | Path, denoiser: Denoiser, mean: torch.Tensor, std: torch.Tensor,
                    held_out: list[str], meta: dict[str, Any], half: bool = False) -> None:
    sd = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone()
          for k, v in denoiser.state_dict().items()}  # a CPU checkpoint, wherever the denoiser trained
    save_blob(path, {"format": FORMAT, "denoiser": denoiser.config.to_dict(), "state_dict": sd,
                     "mean": mean.float().clone(), "std": std.float().clone(), "held_out": list(held_out),
                     "meta": meta})


def load_checkpoint(path: str | Path) -> PriorModel:
    """Load a checkpoint written by `save_checkpoint` (weights_only: no pickled code runs)."""
    blob = load_blob(path, FORMAT, "prior")
    with torch.random.fork_rng(devices=[]):  # the layers' random init must not move the caller's generator
        model = Denoiser(DenoiserConfig(**blob["denoiser"]))
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in blob["state_dict"].items()})
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return PriorModel(model, blob["mean"].float(), blob["std"].float(), list(blob["held_out"]), dict(blob["meta"]))

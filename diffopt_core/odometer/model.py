"""The odometer network (a dilated temporal convolution net over frames), its checkpoint and `predict`.

The net is fully convolutional in time, so one call covers a whole sequence of any length (cost linear in T,
receptive field `receptive_field()` frames at ODOMETER_FPS). Checkpoints are plain dicts of tensors and JSON-able
values, read with torch.load(weights_only=True).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from diffopt_core.io.checkpoint import load_blob, save_blob
from diffopt_core.jobspec import DEFAULT_PRIOR, check_prior, odometer_path
from diffopt_core.odometer.features import (INPUT_DIM, ODOMETER_FPS, SL_CONTACT, SL_HEIGHT, SL_VEL, SL_YAW,
                                            TARGET_DIM, local_inputs)
from diffopt_core.prior.features import heading_vectors, resample_to_fps, rotate_from_heading

FORMAT = "diffopt-odometer-1"
DEFAULT_CHECKPOINT = odometer_path(DEFAULT_PRIOR)


@dataclass(frozen=True)
class OdometerConfig:
    width: int = 128
    """Channels of every block."""
    blocks: int = 4
    """Residual blocks; block i has dilation 2**i."""
    kernel: int = 5
    """Temporal kernel of each convolution."""

    def receptive_field(self) -> int:
        return 1 + 2 * (self.kernel - 1) * sum(2**i for i in range(self.blocks))


class _Block(nn.Module):
    def __init__(self, width: int, kernel: int, dilation: int) -> None:
        super().__init__()
        pad = dilation * (kernel - 1) // 2
        self.norm = nn.LayerNorm(width)
        self.conv1 = nn.Conv1d(width, width, kernel, dilation=dilation, padding=pad, padding_mode="replicate")
        self.conv2 = nn.Conv1d(width, width, kernel, dilation=dilation, padding=pad, padding_mode="replicate")

    def forward(self, x: Tensor) -> Tensor:  # (B, C, T)
        h = self.norm(x.transpose(1, 2)).transpose(1, 2)
        return x + self.conv2(nn.functional.gelu(self.conv1(nn.functional.gelu(h))))


class OdometerNet(nn.Module):
    """(B, T, 126) normalised inputs -> (B, T, 8) outputs (contact logits, then normalised regression targets)."""

    def __init__(self, config: OdometerConfig = OdometerConfig()) -> None:
        super().__init__()
        self.config = config
        self.inp = nn.Conv1d(INPUT_DIM, config.width, 1)
        self.blocks = nn.ModuleList(_Block(config.width, config.kernel, 2**i) for i in range(config.blocks))
        self.out = nn.Conv1d(config.width, TARGET_DIM, 1)

    def forward(self, x: Tensor) -> Tensor:
        h = self.inp(x.transpose(1, 2))
        for block in self.blocks:
            h = block(h)
        return self.out(h).transpose(1, 2)


@dataclass
class OdometerOutput:
    """Per-frame predictions at the caller's frame rate; world quantities are in the caller's world."""

    contact: Tensor
    """(T, 4) probability that left ankle, left toe, right ankle, right toe are planted."""
    velocity_heading: Tensor
    """(T, 2) pelvis planar velocity (x, z) in the heading frame, m/s."""
    velocity_world: Tensor
    """(T, 3) the same turned into the world by the input's own heading (y = 0), m/s."""
    root_height: Tensor
    """(T,) pelvis height above the floor, m."""
    yaw_rate: Tensor
    """(T,) heading change about +Y, rad/s."""


@dataclass
class BodyOdometer:
    """A trained net with its input/target normalisation."""

    net: OdometerNet
    in_mean: Tensor
    in_std: Tensor
    out_mean: Tensor
    out_std: Tensor
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """What report.json calls it: by the data it was trained on (`meta["groups"]`)."""
        return "diffopt-odometer-" + ("+".join(self.meta.get("groups", [])) or "unknown-data")

    def raw(self, inputs: Tensor) -> Tensor:
        """(B, T, 126) unnormalised inputs -> (B, T, 8): contact logits, then targets in physical units."""
        y = self.net((inputs - self.in_mean) / self.in_std)
        return torch.cat((y[..., SL_CONTACT], y[..., 4:] * self.out_std[4:] + self.out_mean[4:]), dim=-1)

    @torch.no_grad()
    def predict(self, joints_world: Tensor, fps: float) -> OdometerOutput:
        """(T, 22, 3) joints in a +Y-up world (any translation) at `fps` -> per-frame predictions at `fps`."""
        j = joints_world.detach().float()
        T = j.shape[0]
        j20 = resample_to_fps(j, fps, ODOMETER_FPS) if T > 1 else j
        if j20.shape[0] < 2:
            j20 = j[[0, -1]] if T > 1 else j.repeat(2, 1, 1)
        y20 = self.raw(local_inputs(j20)[None])[0]
        y = _resample_back(y20, T, fps)
        sc = heading_vectors(j)
        v = torch.stack((y[:, 4], torch.zeros_like(y[:, 4]), y[:, 5]), dim=-1)
        return OdometerOutput(contact=torch.sigmoid(y[:, SL_CONTACT]), velocity_heading=y[:, SL_VEL],
                              velocity_world=rotate_from_heading(v, sc), root_height=y[:, SL_HEIGHT][:, 0],
                              yaw_rate=y[:, SL_YAW][:, 0])


def _resample_back(y20: Tensor, T: int, fps: float) -> Tensor:
    """Linear interpolation of (T20, D) values at ODOMETER_FPS onto T frames at `fps`."""
    t = torch.arange(T, dtype=torch.float64) * (ODOMETER_FPS / fps)
    i0 = t.floor().long().clamp(0, y20.shape[0] - 1)
    i1 = (i0 + 1).clamp(max=y20.shape[0] - 1)
    w = (t - i0.double()).clamp(0, 1).float()[:, None]
    return y20[i0] * (1 - w) + y20[i1] * w


def save_odometer(path: str | Path, model: BodyOdometer) -> None:
    save_blob(path, {"format": FORMAT, "config": asdict(model.net.config),
                     "state_dict": {k: v.half().clone() for k, v in model.net.state_dict().items()},
                     "in_mean": model.in_mean, "in_std": model.in_std, "out_mean": model.out_mean,
                     "out_std": model.out_std, "meta": model.meta})


def load_odometer(path: str | Path) -> BodyOdometer:
    """Load a checkpoint written by `save_odometer` (weights_only: no pickled code runs)."""
    blob = load_blob(path, FORMAT, "odometer")
    with torch.random.fork_rng(devices=[]):  # the layers' random init must not move the caller's generator
        net = OdometerNet(OdometerConfig(**blob["config"]))
    net.load_state_dict({k: v.float() for k, v in blob["state_dict"].items()})
    net.eval()
    return BodyOdometer(net, blob["in_mean"].float(), blob["in_std"].float(), blob["out_mean"].float(),
                        blob["out_std"].float(), dict(blob.get("meta", {})))


_LOADED: dict[Path, BodyOdometer] = {}


def load_default_odometer() -> BodyOdometer | None:
    """The shipped odometer (cached), or None when the checkpoint is not installed."""
    return load_named_odometer(DEFAULT_PRIOR)


def load_named_odometer(name: str) -> BodyOdometer | None:
    """The odometer trained on the data of the prior `name` (`jobspec.ODOMETER_FILES`; cached). The default may be
    absent (None: the fit starts from the camera and says so); any other name must be installed (ConfigError)."""
    check_prior(name)
    path = odometer_path(name)
    if not path.is_file():
        return None
    if path not in _LOADED:
        _LOADED[path] = load_odometer(path)
    return _LOADED[path]

"""Neural motion field (NeMo, paper Sec. 3.1): three MLPs of the phase tau in [0, 1] give local joint rotations
(6D), root orientation (6D) and root translation (metres) per frame.

The phase goes through a radial-basis encoding whose centres grow with the sequence (`frames_per_centre`), so
capacity follows T. Each frame only touches its `support` nearest centres: the first layer is then a gather of
learned columns, and a step costs O(T) instead of O(T x centres). `TensorMotion` is the "learnable parameters"
ablation: the same outputs as free per-frame tensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from diffopt_core.body.canonical import NUM_JOINTS
from diffopt_core.geometry.rotations import rot6d_to_rotmat

_IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


@dataclass(frozen=True)
class FieldConfig:
    width: int = 128
    """Hidden width of each MLP (NeMo used 500-1000 on a GPU; see docs/benchmarks.md for the CPU choice)."""
    depth: int = 3
    """Hidden layers of each MLP (the first one is the radial-basis layer)."""
    frames_per_centre: float = 4.0
    """Frames between neighbouring radial-basis centres; capacity grows with T."""
    min_centres: int = 16
    """At least this many centres, for short clips."""
    support: int = 8
    """Nearest centres each frame reads (the Gaussian is negligible beyond)."""
    head_gain: float = 1e-3
    """Initial scale of the output layers: near identity, never exactly zero (6D -> matrix has a NaN gradient at 0)."""


class RBFLayer(nn.Module):
    """Gaussian radial-basis encoding of tau followed by a linear layer, computed locally (O(T * support))."""

    def __init__(self, num_frames: int, width: int, cfg: FieldConfig) -> None:
        super().__init__()
        self.num_centres = max(cfg.min_centres, math.ceil(num_frames / cfg.frames_per_centre))
        self.support = min(cfg.support, self.num_centres)
        self.columns = nn.Parameter(torch.randn(self.num_centres, width) * math.sqrt(2.0 / 3.0))
        self.bias = nn.Parameter(torch.zeros(width))

    def forward(self, tau: Tensor) -> Tensor:
        pos = tau * (self.num_centres - 1)
        start = (pos.floor().long() - self.support // 2 + 1).clamp(0, self.num_centres - self.support)
        idx = start[:, None] + torch.arange(self.support)
        w = torch.exp(-0.5 * (pos[:, None] - idx.to(pos.dtype)) ** 2)  # width: one centre spacing
        return (w[..., None] * self.columns[idx]).sum(1) + self.bias


class _FieldMLP(nn.Module):
    def __init__(self, num_frames: int, out_dim: int, cfg: FieldConfig, out_bias: Tensor) -> None:
        super().__init__()
        self.rbf = RBFLayer(num_frames, cfg.width, cfg)
        layers: list[nn.Module] = []
        for _ in range(cfg.depth - 1):
            layers += [nn.ReLU(), nn.Linear(cfg.width, cfg.width)]
        layers.append(nn.ReLU())
        self.hidden = nn.Sequential(*layers)
        self.head = nn.Linear(cfg.width, out_dim)
        nn.init.normal_(self.head.weight, std=cfg.head_gain / math.sqrt(cfg.width))
        with torch.no_grad():
            self.head.bias.copy_(out_bias)

    def forward(self, tau: Tensor) -> Tensor:
        return self.head(self.hidden(self.rbf(tau)))

    @torch.no_grad()
    def solve_head(self, tau: Tensor, target: Tensor, ridge: float) -> None:
        """Least-squares output layer for the current hidden features (a random-features start for stage 1)."""
        H = self.hidden(self.rbf(tau))
        H1 = torch.cat((H, torch.ones_like(H[:, :1])), 1).double()
        A = H1.T @ H1
        A += ridge * A.diagonal().mean() * torch.eye(A.shape[0], dtype=A.dtype)
        sol = torch.linalg.solve(A, H1.T @ target.double())
        self.head.weight.copy_(sol[:-1].T.float())
        self.head.bias.copy_(sol[-1].float())


@dataclass
class MotionSample:
    """What a motion representation returns for T frames (world frame, +Y up)."""

    local_rotmats: Tensor  # (T, 22, 3, 3); [:, 0] is the root orientation
    root_trans: Tensor  # (T, 3)
    pose_6d: Tensor  # (T, 21, 6)
    orient_6d: Tensor  # (T, 6)


def _assemble(pose6: Tensor, orient6: Tensor, trans: Tensor) -> MotionSample:
    T = trans.shape[0]
    pose6 = pose6.reshape(T, NUM_JOINTS - 1, 6)
    R = rot6d_to_rotmat(torch.cat((orient6[:, None], pose6), dim=1))
    return MotionSample(local_rotmats=R, root_trans=trans, pose_6d=pose6, orient_6d=orient6)


class MotionField(nn.Module):
    """f_theta, f_phi, f_x of the paper: one MLP each."""

    def __init__(self, num_frames: int, cfg: FieldConfig, trans_offset: Tensor) -> None:
        super().__init__()
        ident = torch.tensor(_IDENTITY_6D)
        self.num_frames = num_frames
        self.pose = _FieldMLP(num_frames, 6 * (NUM_JOINTS - 1), cfg, ident.repeat(NUM_JOINTS - 1))
        self.orient = _FieldMLP(num_frames, 6, cfg, ident)
        self.trans = _FieldMLP(num_frames, 3, cfg, trans_offset.float())
        self.register_buffer("tau", torch.linspace(0.0, 1.0, num_frames), persistent=False)

    def forward(self) -> MotionSample:
        return _assemble(self.pose(self.tau), self.orient(self.tau), self.trans(self.tau))

    def initialise_to(self, pose6: Tensor, orient6: Tensor, trans: Tensor, ridge: float = 1e-3) -> None:
        """Start stage 1 close to its target: solve each output layer in closed form."""
        self.pose.solve_head(self.tau, pose6.reshape(self.num_frames, -1), ridge)
        self.orient.solve_head(self.tau, orient6, ridge)
        self.trans.solve_head(self.tau, trans, ridge)


class TensorMotion(nn.Module):
    """Ablation "learnable-params": free per-frame tensors instead of the field."""

    def __init__(self, num_frames: int, trans_offset: Tensor) -> None:
        super().__init__()
        ident = torch.tensor(_IDENTITY_6D)
        self.pose6 = nn.Parameter(ident.repeat(num_frames, NUM_JOINTS - 1))
        self.orient6 = nn.Parameter(ident.repeat(num_frames, 1))
        self.trans = nn.Parameter(trans_offset.float().repeat(num_frames, 1))

    def forward(self) -> MotionSample:
        return _assemble(self.pose6, self.orient6, self.trans)

    @torch.no_grad()
    def initialise_to(self, pose6: Tensor, orient6: Tensor, trans: Tensor, ridge: float = 0.0) -> None:
        self.pose6.copy_(pose6.reshape(self.pose6.shape))
        self.orient6.copy_(orient6)
        self.trans.copy_(trans)

"""Per-frame camera refinement on top of the input (SLAM) camera (paper Sec. 3.3, "learnable camera parameters").

R_cam = orthonormalise(R_in(6D) + b_R), t_cam = t_in * s_t + b_t, f = f_in * s_f. Following method.md, the scales
s_t and s_f are per sequence (log-parameterised, so always positive) and b_R, b_t per frame; their size and
roughness are penalised by `regularizer()`. Projection: OpenCV pinhole, +Z forward.

With `bias_on="centre"` the translation bias moves the camera centre instead: t_cam = -R_cam (s_t C_in + b_t),
C_in = -R_in^T t_in. A rotation bias then turns the camera about its own centre. On t_cam it turns the camera about
the world origin, which moves the centre by |t_cam| x the angle, unpenalised.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn

from diffopt_core.geometry.rotations import rot6d_to_rotmat, rotmat_to_rot6d


class CameraRefinement(nn.Module):
    def __init__(self, R_in: Tensor, t_in: Tensor, intrinsics: Tensor, init_scale: float = 1.0,
                 trust: Tensor | None = None, static: bool = False,
                 bias_on: Literal["translation", "centre"] = "translation") -> None:
        """`trust` (T,) weights the pull of b_t towards zero per frame (where the input translation is not trusted,
        only its roughness is penalised); `static` puts every camera centre at the input centres' mean and keeps it
        there (a tripod, perhaps panning): the rotation and focal length are still refined."""
        super().__init__()
        T = R_in.shape[0]
        self.register_buffer("trust", torch.ones(T) if trust is None else trust.float())
        self.register_buffer("r6_in", rotmat_to_rot6d(R_in).float())
        self.register_buffer("t_in", t_in.float())
        self.register_buffer("K_in", intrinsics.float())
        self.b_R = nn.Parameter(torch.zeros(T, 6))
        self.log_s_t = nn.Parameter(torch.tensor(float(torch.log(torch.tensor(init_scale)))))
        self.b_t = nn.Parameter(torch.zeros(T, 3))
        self.log_s_f = nn.Parameter(torch.zeros(()))
        self.static = static
        self.bias_on = bias_on
        centres = -(R_in.transpose(1, 2) @ t_in[..., None])[..., 0].float()
        self.register_buffer("centres_in", centres)
        self.register_buffer("centre_in", centres.mean(0, keepdim=True).expand_as(centres).clone())
        if static:
            for p in (self.b_t, self.log_s_t):
                p.requires_grad_(False)

    def rotation(self) -> Tensor:
        return rot6d_to_rotmat(self.r6_in + self.b_R)

    def translation(self) -> Tensor:
        if self.static:
            return -(self.rotation() @ self.centre_in[..., None])[..., 0]
        if self.bias_on == "centre":
            return -(self.rotation() @ (self.centres_in * torch.exp(self.log_s_t) + self.b_t)[..., None])[..., 0]
        return self.t_in * torch.exp(self.log_s_t) + self.b_t

    def intrinsics(self) -> Tensor:
        s = torch.exp(self.log_s_f)
        return torch.cat((self.K_in[:, :2] * s, self.K_in[:, 2:]), dim=1)

    def project(self, points_world: Tensor) -> tuple[Tensor, Tensor]:
        """(T, N, 3) world points -> pixels (T, N, 2) and camera depth (T, N)."""
        R, t, K = self.rotation(), self.translation(), self.intrinsics()
        pc = torch.einsum("tab,tnb->tna", R, points_world) + t[:, None]
        z = pc[..., 2]
        zc = z.clamp_min(1e-3)
        uv = torch.stack((K[:, None, 0] * pc[..., 0] / zc + K[:, None, 2], K[:, None, 1] * pc[..., 1] / zc + K[:, None, 3]), -1)
        return uv, z

    def regularizer(self) -> Tensor:
        """Magnitude and second-difference roughness of the per-frame biases (b_t in metres)."""
        mag = self.b_R.pow(2).sum(-1).mean() + (self.trust * self.b_t.pow(2).sum(-1)).mean()
        if self.b_R.shape[0] < 3:
            return mag
        rough = (self.b_R[2:] - 2 * self.b_R[1:-1] + self.b_R[:-2]).pow(2).sum(-1).mean()
        rough = rough + (self.b_t[2:] - 2 * self.b_t[1:-1] + self.b_t[:-2]).pow(2).sum(-1).mean()
        return mag + 100.0 * rough

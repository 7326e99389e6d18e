"""Rotation conversions in PyTorch, batched over any leading dimensions.

Conventions: rotation matrices act on column vectors (x' = R x); the 6D representation is the first two
columns of R (Zhou et al. 2019), stored as (..., 6) = (col0, col1); quaternions are XYZW with a non-negative
w where a sign must be chosen; axis-angle vectors are in radians.
"""

from __future__ import annotations

import torch
from torch import Tensor

_EPS = 1e-8


def rot6d_to_rotmat(d6: Tensor) -> Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt on the two stored columns."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1, eps=_EPS)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = torch.nn.functional.normalize(b2, dim=-1, eps=_EPS)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def rotmat_to_rot6d(R: Tensor) -> Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns."""
    return torch.cat((R[..., :, 0], R[..., :, 1]), dim=-1)


def skew(v: Tensor) -> Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrix."""
    zero = torch.zeros_like(v[..., 0])
    x, y, z = v.unbind(-1)
    return torch.stack((zero, -z, y, z, zero, -x, -y, x, zero), dim=-1).reshape(v.shape[:-1] + (3, 3))


def axis_angle_to_rotmat(aa: Tensor) -> Tensor:
    """(..., 3) radians -> (..., 3, 3), Rodrigues with a Taylor branch near zero."""
    theta2 = (aa * aa).sum(-1, keepdim=True).unsqueeze(-1)
    theta = torch.sqrt(theta2.clamp_min(1e-12))
    small = theta2 < 1e-8
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(1e-12))
    K = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(K.shape)
    return eye + a * K + b * (K @ K)


def rotmat_to_quat(R: Tensor) -> Tensor:
    """(..., 3, 3) -> (..., 4) XYZW unit quaternion with w >= 0 (Shepperd's method, branch-free)."""
    m = R
    t0 = 1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    t1 = 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2]
    t2 = 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2]
    t3 = 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]
    q_w = torch.stack((m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1], t0), -1)
    q_x = torch.stack((t1, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]), -1)
    q_y = torch.stack((m[..., 0, 1] + m[..., 1, 0], t2, m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]), -1)
    q_z = torch.stack((m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], t3, m[..., 1, 0] - m[..., 0, 1]), -1)
    cands = torch.stack((q_w, q_x, q_y, q_z), dim=-2)
    best = torch.stack((t0, t1, t2, t3), dim=-1).argmax(-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = torch.nn.functional.normalize(q, dim=-1)
    return torch.where(q[..., 3:4] < 0, -q, q)


def quat_to_rotmat(q: Tensor) -> Tensor:
    """(..., 4) XYZW -> (..., 3, 3); the quaternion need not be unit."""
    q = torch.nn.functional.normalize(q, dim=-1)
    x, y, z, w = q.unbind(-1)
    return torch.stack((
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ), dim=-1).reshape(q.shape[:-1] + (3, 3))


def rotmat_to_axis_angle(R: Tensor) -> Tensor:
    """(..., 3, 3) -> (..., 3) radians, through the quaternion (stable at 0 and pi)."""
    q = rotmat_to_quat(R)
    xyz, w = q[..., :3], q[..., 3:]
    s = xyz.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(s, w)
    scale = torch.where(s < 1e-8, 2.0 / w.clamp_min(1e-8), angle / s.clamp_min(1e-12))
    return xyz * scale


def axis_rotmat(axis: str, angle: Tensor) -> Tensor:
    """Rotation about one of 'X', 'Y', 'Z' by `angle` radians: (...,) -> (..., 3, 3)."""
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    rows = {
        "X": (one, zero, zero, zero, c, -s, zero, s, c),
        "Y": (c, zero, s, zero, one, zero, -s, zero, c),
        "Z": (c, -s, zero, s, c, zero, zero, zero, one),
    }[axis.upper()]
    return torch.stack(rows, dim=-1).reshape(angle.shape + (3, 3))


def euler_to_rotmat(angles: Tensor, order: str) -> Tensor:
    """(..., 3) radians in `order` (e.g. 'ZXY') -> R = R_order[0] @ R_order[1] @ R_order[2] (BVH convention)."""
    R = axis_rotmat(order[0], angles[..., 0])
    for k in (1, 2):
        R = R @ axis_rotmat(order[k], angles[..., k])
    return R


def rotmat_to_euler(R: Tensor, order: str) -> Tensor:
    """Inverse of `euler_to_rotmat` for the six Tait-Bryan orders: (..., 3, 3) -> (..., 3) radians."""
    idx = {"X": 0, "Y": 1, "Z": 2}
    i, j, k = (idx[a] for a in order.upper())
    if len({i, j, k}) != 3:
        raise ValueError(f"only Tait-Bryan orders are supported, got {order!r}")
    # For R = Ri(a) Rj(b) Rk(c): R[i,k] = sign * sin(b), with sign +1 for cyclic (i,j,k).
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sb = (sign * R[..., i, k]).clamp(-1.0, 1.0)
    b = torch.asin(sb)
    a = torch.atan2(-sign * R[..., j, k], R[..., k, k])
    c = torch.atan2(-sign * R[..., i, j], R[..., i, i])
    return torch.stack((a, b, c), dim=-1)


def yaw_rotmat(angle: Tensor) -> Tensor:
    """Rotation about the world up axis (+Y)."""
    return axis_rotmat("Y", angle)


def heading_angle(R_world_from_body: Tensor) -> Tensor:
    """Yaw (about +Y) of the body's forward axis +Z after rotation: (..., 3, 3) -> (...,) radians."""
    fwd = R_world_from_body[..., :, 2]
    return torch.atan2(fwd[..., 0], fwd[..., 2])


def project_to_so3(M: Tensor) -> Tensor:
    """Nearest rotation to each (..., 3, 3) matrix (SVD with a determinant fix)."""
    U, _, Vh = torch.linalg.svd(M)
    d = torch.det(U @ Vh)
    D = torch.diag_embed(torch.stack((torch.ones_like(d), torch.ones_like(d), d), dim=-1))
    return U @ D @ Vh

"""Inverse kinematics from joint positions to canonical local rotations (retargeting, scenario ground truth,
the video front-end's initial pose).

Each joint's world rotation is chosen so that its rest bones point along the target bones: joints with several
children (pelvis, spine3) by a Kabsch fit over the child offsets; joints with one child by the smallest rotation
that turns the parent-carried rest bone onto the target bone, so twist is inherited from the parent (twist about
a bone is unobservable from positions); leaves copy their parent. Frame: +Y up, metres.
"""

from __future__ import annotations

import torch
from torch import Tensor

from diffopt_core.body.canonical import NUM_JOINTS, PARENTS

_CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS)
)


def kabsch(src: Tensor, dst: Tensor, weights: Tensor | None = None) -> Tensor:
    """Rotation R (..., 3, 3) minimising sum w |R src_i - dst_i|^2 for point sets (..., N, 3) (not centred)."""
    if weights is not None:
        src = src * weights[..., None]
    H = src.transpose(-1, -2) @ dst  # (..., 3, 3)
    U, _, Vh = torch.linalg.svd(H)
    d = torch.det(Vh.transpose(-1, -2) @ U.transpose(-1, -2))
    D = torch.diag_embed(torch.stack((torch.ones_like(d), torch.ones_like(d), d), dim=-1))
    return Vh.transpose(-1, -2) @ D @ U.transpose(-1, -2)


def rotation_between(a: Tensor, b: Tensor) -> Tensor:
    """Smallest rotation (..., 3, 3) turning direction a onto direction b (both (..., 3), any length)."""
    a = torch.nn.functional.normalize(a, dim=-1, eps=1e-9)
    b = torch.nn.functional.normalize(b, dim=-1, eps=1e-9)
    v = torch.cross(a, b, dim=-1)
    c = (a * b).sum(-1)
    # Antiparallel: rotate by pi about any axis orthogonal to a.
    helper = torch.where((a[..., :1].abs() < 0.9), torch.tensor([1.0, 0, 0], dtype=a.dtype), torch.tensor([0, 1.0, 0], dtype=a.dtype))
    ortho = torch.nn.functional.normalize(torch.cross(a, helper, dim=-1), dim=-1)
    from diffopt_core.geometry.rotations import skew

    K = skew(v)
    eye = torch.eye(3, dtype=a.dtype).expand(K.shape)
    general = eye + K + (K @ K) / (1 + c).clamp_min(1e-9)[..., None, None]
    flip = 2 * ortho[..., :, None] * ortho[..., None, :] - eye
    return torch.where((c < -0.999999)[..., None, None], flip, general)


def joints_to_global_rotmats(joints: Tensor, rest_joints: Tensor) -> Tensor:
    """(..., 22, 3) target joints, (22, 3) rest joints -> world rotations (..., 22, 3, 3)."""
    rest_joints = rest_joints.to(joints.dtype)
    G: list[Tensor | None] = [None] * NUM_JOINTS
    batch = joints.shape[:-2]
    eye = torch.eye(3, dtype=joints.dtype).expand(batch + (3, 3))
    for j in range(NUM_JOINTS):
        kids = _CHILDREN[j]
        parent_R = eye if PARENTS[j] < 0 else G[PARENTS[j]]
        if len(kids) >= 2:
            src = (rest_joints[list(kids)] - rest_joints[j]).expand(batch + (len(kids), 3))
            dst = joints[..., list(kids), :] - joints[..., j : j + 1, :]
            G[j] = kabsch(src, dst)
        elif len(kids) == 1:
            c = kids[0]
            carried = (parent_R @ (rest_joints[c] - rest_joints[j])[:, None])[..., 0]
            G[j] = rotation_between(carried, joints[..., c, :] - joints[..., j, :]) @ parent_R
        else:
            G[j] = parent_R
    return torch.stack(G, dim=-3)


def global_to_local_rotmats(global_rotmats: Tensor) -> Tensor:
    """World rotations (..., 22, 3, 3) -> local rotations relative to the parent; index 0 stays global."""
    parents = torch.tensor([0] + list(PARENTS[1:]))
    parent_R = global_rotmats[..., parents, :, :]
    local = parent_R.transpose(-1, -2) @ global_rotmats
    return torch.cat((global_rotmats[..., :1, :, :], local[..., 1:, :, :]), dim=-3)


def joints_to_local_rotmats(joints: Tensor, rest_joints: Tensor) -> Tensor:
    """(..., 22, 3), (22, 3) -> (..., 22, 3, 3) local rotations whose FK (with root at joints[..., 0, :])
    reproduces the target bone directions; bone lengths are those of `rest_joints`."""
    return global_to_local_rotmats(joints_to_global_rotmats(joints, rest_joints))

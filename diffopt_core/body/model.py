"""The canonical body: a linear shape space over an Anny-derived mesh and the 22 canonical joints.

Frame: +Y up, metres, the body faces +Z with its left side towards +X, feet on y = 0 in the rest pose (Anny's
A-pose). Forward kinematics follows SMPL: a joint's local rotation turns the segment from that joint to its
children about the joint, relative to the parent's frame; index 0 is the pelvis's world orientation.
The optimisation only needs `rest_joints` and `forward_kinematics`; vertices are for export and MPVPE.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from diffopt_core.body.canonical import BODY_MODEL_NAME, BODY_NAME_PATTERN, JOINT_INDEX, NUM_JOINTS, PARENTS
from diffopt_core.errors import ConfigError, FormatError

ASSET_PATH = Path(__file__).with_name("assets") / "canonical_body.npz"
DEFAULT_BODY_DIR = Path.home() / ".diffopt" / "bodies"
"""Folder of user-built body assets (`<name>.npz`, e.g. from `diffopt body import-smpl`) unless the caller names
another (the CLI's and the worker's DIFFOPT_BODY_DIR)."""
A_POSE = "a-pose"
SMPL_T_POSE = "smpl-t-pose"
REST_POSES = (A_POSE, SMPL_T_POSE)

# COCO-17 from canonical joints: indices >= 0 are joints, -1..-5 are the five face points (nose, eyes, ears).
_COCO_SOURCE = (-1, -2, -3, -4, -5, *(JOINT_INDEX[n] for n in (
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")))
_FACE_PARENT = JOINT_INDEX["head"]


def _levels(parents: tuple[int, ...]) -> list[list[int]]:
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return [[j for j in range(len(parents)) if depth[j] == d] for d in range(max(depth) + 1)]


_LEVELS = _levels(PARENTS)


@dataclass(frozen=True)
class CanonicalBody:
    """Shape space and skinning data, as tensors; built by `load_body` from the shipped asset."""

    mean: Tensor  # (V + 22 + 5, 3)
    basis: Tensor  # (S, V + 22 + 5, 3)
    num_vertices: int
    faces: np.ndarray  # (F, 3) int32
    skin_joints: np.ndarray  # (V, 4) canonical joint indices
    skin_weights: np.ndarray  # (V, 4), rows sum to 1
    name: str = BODY_MODEL_NAME
    rest_pose: str = A_POSE
    """What identity local rotations look like: Anny's A-pose, or SMPL's T-pose for assets built from SMPL."""
    licence: str = "CC0 (MakeHuman assets via Anny, Apache-2.0 code)"

    @property
    def num_shape(self) -> int:
        return int(self.basis.shape[0])

    def _points(self, shape: Tensor | None) -> Tensor:
        if shape is None:
            return self.mean
        shape = torch.as_tensor(shape, dtype=self.mean.dtype)
        if shape.shape[-1] > self.num_shape:
            shape = shape[..., : self.num_shape]
        basis = self.basis[: shape.shape[-1]]
        return self.mean + torch.einsum("s,svc->vc", shape, basis)

    def rest_joints(self, shape: Tensor | None = None) -> Tensor:
        """(22, 3) rest joint positions for shape coefficients (S,) (None = mean shape)."""
        V = self.num_vertices
        return self._points(shape)[V : V + NUM_JOINTS]

    def rest_face_points(self, shape: Tensor | None = None) -> Tensor:
        """(5, 3) nose, left eye, right eye, left ear, right ear in the rest pose."""
        return self._points(shape)[self.num_vertices + NUM_JOINTS :]

    def rest_vertices(self, shape: Tensor | None = None) -> Tensor:
        """(V, 3) rest mesh vertices."""
        return self._points(shape)[: self.num_vertices]

    def height(self, shape: Tensor | None = None) -> float:
        return float(self.rest_vertices(shape)[:, 1].max())

    def forward_kinematics(self, local_rotmats: Tensor, root_trans: Tensor, rest_joints: Tensor) -> tuple[Tensor, Tensor]:
        """(..., 22, 3, 3), (..., 3), (22, 3) -> joints (..., 22, 3), global rotations (..., 22, 3, 3)."""
        return forward_kinematics(local_rotmats, root_trans, rest_joints)

    def rotations_from(self, local_rotmats: Tensor, rest_pose: str, rest_joints: Tensor) -> Tensor:
        """Local rotations relative to `rest_pose` ("body" = this body's own, "a-pose" = the shipped body's,
        "smpl-t-pose") -> relative to this body's rest pose."""
        from diffopt_core.body.rest_pose import from_t_pose, t_pose_alignment, to_t_pose

        if rest_pose in ("body", self.rest_pose):
            return local_rotmats
        if rest_pose == SMPL_T_POSE and self.rest_pose == A_POSE:
            return from_t_pose(local_rotmats, t_pose_alignment(rest_joints).to(local_rotmats.dtype))
        if rest_pose == A_POSE and self.rest_pose == SMPL_T_POSE:  # e.g. a video bundle (IK on the shipped body)
            a_pose = load_body().rest_joints().to(local_rotmats.dtype)
            return to_t_pose(local_rotmats, t_pose_alignment(a_pose))
        raise ConfigError(f"cannot convert rotations relative to {rest_pose!r} onto the {self.rest_pose!r} of "
                          f"body {self.name!r}")

    def coco_keypoints(self, joints: Tensor, global_rotmats: Tensor, shape: Tensor | None = None) -> Tensor:
        """(..., 22, 3), (..., 22, 3, 3) -> (..., 17, 3) COCO-17 points in the same frame as `joints`."""
        rest_j = self.rest_joints(shape).to(joints.dtype)
        offsets = (self.rest_face_points(shape).to(joints.dtype) - rest_j[_FACE_PARENT])  # (5, 3)
        head_R = global_rotmats[..., _FACE_PARENT, :, :]
        face = joints[..., _FACE_PARENT, None, :] + torch.einsum("...ab,kb->...ka", head_R, offsets)
        index = torch.tensor([s if s >= 0 else NUM_JOINTS + (-s - 1) for s in _COCO_SOURCE])
        return torch.cat((joints, face), dim=-2).index_select(-2, index)

    def skin(self, local_rotmats: Tensor, root_trans: Tensor, shape: Tensor | None = None) -> Tensor:
        """Linear blend skinning: (T, 22, 3, 3), (T, 3) -> posed vertices (T, V, 3).

        Blends the 22 joint transforms per vertex first (x' = (sum_k w_k G_k) x + sum_k w_k (p_k - G_k r_k)),
        which costs O(T V) 3x3 products instead of O(4 T V).
        """
        rest_j = self.rest_joints(shape).to(local_rotmats.dtype)
        verts = self.rest_vertices(shape).to(local_rotmats.dtype)
        joints, G = forward_kinematics(local_rotmats, root_trans, rest_j)
        dense = torch.zeros(self.num_vertices, NUM_JOINTS, dtype=verts.dtype)
        dense.scatter_add_(1, torch.as_tensor(self.skin_joints.astype(np.int64)),
                           torch.as_tensor(self.skin_weights, dtype=verts.dtype))
        offset = joints - torch.einsum("tkab,kb->tka", G, rest_j)  # (T, 22, 3)
        A = torch.einsum("vk,tkab->tvab", dense, G)
        b = torch.einsum("vk,tka->tva", dense, offset)
        return torch.einsum("tvab,vb->tva", A, verts) + b


def forward_kinematics(local_rotmats: Tensor, root_trans: Tensor, rest_joints: Tensor) -> tuple[Tensor, Tensor]:
    """SMPL-style FK over the canonical tree, vectorised per tree level (depth 8, not 22 sequential steps)."""
    rest_joints = rest_joints.to(local_rotmats.dtype)
    parents = torch.tensor(PARENTS[1:])
    offsets = rest_joints[1:] - rest_joints[parents]  # (21, 3)
    G = [None] * NUM_JOINTS
    P = [None] * NUM_JOINTS
    G[0] = local_rotmats[..., 0, :, :]
    P[0] = root_trans
    for level in _LEVELS[1:]:
        for j in level:
            k = PARENTS[j]
            G[j] = G[k] @ local_rotmats[..., j, :, :]
            P[j] = P[k] + (G[k] @ offsets[j - 1, :, None])[..., 0]
    return torch.stack(P, dim=-2), torch.stack(G, dim=-3)


def load_body(path: str | None = None) -> CanonicalBody:
    """Load a body asset (default: the shipped canonical body) as float64 tensors (cheap at this size); cached
    until the file changes, so a long-running worker sees a re-imported asset."""
    p = Path(path) if path else ASSET_PATH
    try:
        stamp = p.stat().st_mtime_ns
    except OSError:
        stamp = None
    return _load_body(str(p), stamp)


@lru_cache(maxsize=4)
def _load_body(path: str, stamp: int | None) -> CanonicalBody:
    p = Path(path)
    try:
        data = np.load(p)
        meta = {k: str(data[k]) for k in ("name", "rest_pose", "licence") if k in data.files}
        body = CanonicalBody(
            mean=torch.from_numpy(data["mean"].astype(np.float64)),
            basis=torch.from_numpy(data["basis"].astype(np.float64)),
            num_vertices=int(data["num_vertices"]),
            faces=data["faces"],
            skin_joints=data["skin_joints"],
            skin_weights=data["skin_weights"],
            **meta,
        )
    except (OSError, KeyError, ValueError) as exc:
        raise FormatError(f"cannot read the body asset ({exc}); rebuild it with "
                          "`python -m diffopt_core.body.build_asset` (or `diffopt body import-smpl`)",
                          path=str(p)) from exc
    if body.rest_pose not in REST_POSES:
        raise FormatError(f"rest_pose {body.rest_pose!r} is not one of {', '.join(REST_POSES)}", path=str(p))
    return body


def body_for(spec: str | None = None, body_dir: Path | None = None) -> CanonicalBody:
    """The body named `spec`: None or the shipped name, a user-built asset `<body_dir>/<spec>.npz` (default
    `DEFAULT_BODY_DIR`), or a path."""
    if spec in (None, "", BODY_MODEL_NAME):
        return load_body()
    as_path = Path(spec)
    if as_path.suffix == ".npz" or len(as_path.parts) > 1:
        if not as_path.is_file():
            raise ConfigError(f"body asset {spec} does not exist")
        return load_body(str(as_path.resolve()))
    installed = Path(body_dir or DEFAULT_BODY_DIR) / f"{spec}.npz"
    if not installed.is_file():
        raise ConfigError(f"body model {spec!r} is not installed: looked for {installed} (build it with "
                          f"`diffopt body import-smpl MODEL --name {spec}`, or set DIFFOPT_BODY_DIR); "
                          f"the shipped body is {BODY_MODEL_NAME!r}")
    body = load_body(str(installed))
    if body.name != spec:
        raise ConfigError(f"{installed} holds body {body.name!r}, not {spec!r}")
    return body

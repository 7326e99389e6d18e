"""Standard rig presets for the exports: the canonical 22 joints renamed and re-rested as other tools expect.

A preset (`RIG_PRESETS`, names in `diffopt_core.jobspec.RIGS`) gives each canonical joint a bone name, says
whether a floor `root` bone sits above the pelvis, adds leaf end bones, and says whether the rest pose is the
T-pose. Axes and units are the core's: right-handed, +Y up, metres, the body faces +Z, its left is +X.

T-pose rest (`tpose_rotations`): the canonical A-pose posed with rotations Q that make the upper arm and
forearm point along +X (left) / -X (right), thigh and shin straight down (-Y), and the ankle-to-ball direction
forward (+Z, its pitch kept). Spine, neck, head, collars and wrists keep their A-pose orientation. Every rig
bone's rest frame is world-aligned (identity global rotation at rest), as in the canonical rig.

Exact retarget: with canonical global rotations G_j (rest: identity) and the T-pose's global rotations QG_j,
the rig's global rotation is G'_j = G_j QG_j^T, so its local rotation is L'_j = QG_k L_j QG_j^T (k the parent);
then G'_k (t_j - t_k) = G_j QG_k^T QG_k (r_j - r_k) = G_k (r_j - r_k) for T-pose offsets t and A-pose offsets
r: every joint lands where the canonical one does, on every frame, to float rounding.

Toe bones: the canonical `left_foot` / `right_foot` joint is the ball of the foot (the toe base, 13 cm ahead
of the ankle on the shipped body), so it is each preset's toe bone (LeftToeBase, ball_l, LeftToes), carrying the
toes' skin weights as before. Mixamo's leaf bones `LeftToe_End` / `RightToe_End` (at the toe tip: the foremost
vertex weighted to the toe, straight ahead of the ball) and `HeadTop_End` (the top of the head's vertices,
straight above the head joint) carry no weight and no animation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from diffopt_core.body.canonical import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS
from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import DEFAULT_RIG, RIGS


@dataclass(frozen=True)
class RigPreset:
    """How one tool names and rests the canonical skeleton."""

    name: str
    """Preset name (one of `jobspec.RIGS`)."""
    bone_names: dict[str, str]
    """Canonical joint name -> the tool's bone name, for all 22 joints."""
    root: str | None
    """Name of the floor root bone above the pelvis (it carries the ground trajectory), None for none (the pelvis
    then carries the whole world translation)."""
    end_bones: tuple[tuple[str, str, str], ...] = ()
    """Leaf end bones: (name, canonical parent joint, "head_top" | "toe_tip")."""
    tpose: bool = True
    """Rest pose: the T-pose (True) or the body's own A-pose (False, the canonical rig)."""
    humanoid: str = ""
    """Where it imports as a humanoid (docs/exports.md)."""


def _sided(left: dict[str, str], right_of: "callable") -> dict[str, str]:  # type: ignore[valid-type]
    out = dict(left)
    for k, v in left.items():
        if k.startswith("left_"):
            out["right_" + k[5:]] = right_of(v)
    return out


def _mixamo() -> RigPreset:
    p = "mixamorig:"
    names = _sided({"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
                    "head": "Head", "left_collar": "LeftShoulder", "left_shoulder": "LeftArm",
                    "left_elbow": "LeftForeArm", "left_wrist": "LeftHand", "left_hip": "LeftUpLeg",
                    "left_knee": "LeftLeg", "left_ankle": "LeftFoot", "left_foot": "LeftToeBase"},
                   lambda v: v.replace("Left", "Right"))
    return RigPreset("mixamo", {k: p + v for k, v in names.items()}, None,
                     ((p + "HeadTop_End", "head", "head_top"), (p + "LeftToe_End", "left_foot", "toe_tip"),
                      (p + "RightToe_End", "right_foot", "toe_tip")),
                     humanoid="Mixamo-named FBX: Unity Humanoid auto-maps, UE5 IK Retargeter, Blender add-ons")


def _ue5() -> RigPreset:
    names = _sided({"pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02", "spine3": "spine_03",
                    "neck": "neck_01", "head": "head", "left_collar": "clavicle_l", "left_shoulder": "upperarm_l",
                    "left_elbow": "lowerarm_l", "left_wrist": "hand_l", "left_hip": "thigh_l", "left_knee": "calf_l",
                    "left_ankle": "foot_l", "left_foot": "ball_l"},
                   lambda v: v[:-2] + "_r")
    return RigPreset("ue5", names, "root", humanoid="UE5 IK Retargeter (UE4 Mannequin chain names)")


def _unity() -> RigPreset:
    names = _sided({"pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "spine3": "UpperChest", "neck": "Neck",
                    "head": "Head", "left_collar": "LeftShoulder", "left_shoulder": "LeftUpperArm",
                    "left_elbow": "LeftLowerArm", "left_wrist": "LeftHand", "left_hip": "LeftUpperLeg",
                    "left_knee": "LeftLowerLeg", "left_ankle": "LeftFoot", "left_foot": "LeftToes"},
                   lambda v: v.replace("Left", "Right"))
    return RigPreset("unity-humanoid", names, None, humanoid="Unity Humanoid Avatar (auto-mapped by bone name)")


RIG_PRESETS: dict[str, RigPreset] = {
    "canonical": RigPreset("canonical", {n: n for n in JOINT_NAMES}, "root", tpose=False,
                           humanoid="none by name (the project's own names; map it by hand)"),
    "mixamo": _mixamo(), "ue5": _ue5(), "unity-humanoid": _unity(),
}
assert tuple(RIG_PRESETS) == RIGS


def rig_preset(name: str | None) -> RigPreset:
    """The preset called `name` (None: the canonical rig), or a ConfigError naming the choices."""
    key = DEFAULT_RIG if name is None else name
    if key not in RIG_PRESETS:
        raise ConfigError(f"unknown rig {name!r}; choose one of {list(RIGS)}")
    return RIG_PRESETS[key]


def gltf_node_name(name: str) -> str:
    """A bone name as a glTF node name: `:` and the other characters three.js rewrites dropped
    (`mixamorig:Hips` -> `mixamorigHips`, the name three.js gives a Mixamo FBX's bone)."""
    return "".join(c for c in name if c.isascii() and (c.isalnum() or c in "_-")).replace("-", "_")


@dataclass(frozen=True)
class RiggedMotion:
    """A motion on a preset's skeleton. Bones: the floor root (if any), the 22 joints in canonical order, then the
    end bones; parents precede children. B bones, T frames."""

    preset: RigPreset
    names: tuple[str, ...]
    """(B,) the tool's bone names."""
    parents: tuple[int, ...]
    """(B,) parent bone index, -1 for the top bone."""
    joint_of: tuple[int, ...]
    """(B,) canonical joint index of each bone, -1 for the root and end bones."""
    rest: np.ndarray
    """(B, 3) rest-pose bone positions (the T-pose, or the A-pose for the canonical rig), metres."""
    local_R: np.ndarray
    """(T, B, 3, 3) local rotations relative to the world-aligned rest frames (the top bone's: world)."""
    root_trans: np.ndarray
    """(T, 3) the pelvis's world position."""
    rest_R: np.ndarray
    """(B, 3, 3) QG: the global rotation that takes the canonical A-pose bone to the rig's rest pose."""
    canonical_rest: np.ndarray
    """(22, 3) the canonical A-pose joints the mesh is bound to."""

    @property
    def pelvis(self) -> int:
        return self.joint_of.index(0)

    def bind_matrices(self) -> np.ndarray:
        """(B, 4, 4) each bone's global transform when the body is in the canonical A-pose (the mesh's bind
        pose): rotation QG^T, at the A-pose joint. Skinning with their inverses is the canonical skinning."""
        M = np.tile(np.eye(4), (len(self.names), 1, 1))
        for b, (j, k) in enumerate(zip(self.joint_of, self.parents)):
            M[b, :3, :3] = self.rest_R[b].T
            if j >= 0:
                M[b, :3, 3] = self.canonical_rest[j]
            elif k < 0:  # the floor root: no rotation, same place
                M[b, :3, 3] = self.rest[b]
            else:  # an end bone, rigidly on its parent
                M[b, :3, 3] = M[k, :3, 3] + M[k, :3, :3] @ (self.rest[b] - self.rest[k])
        return M

    def world_positions(self) -> np.ndarray:
        """(T, B, 3) forward kinematics of the rig (the pelvis at `root_trans`)."""
        T, B = self.local_R.shape[:2]
        G = np.empty_like(self.local_R)
        p = np.empty((T, B, 3))
        for b, k in enumerate(self.parents):
            if b == self.pelvis:
                G[:, b] = (G[:, k] if k >= 0 else np.eye(3)) @ self.local_R[:, b]
                p[:, b] = self.root_trans
            elif k < 0:
                G[:, b] = self.local_R[:, b]
                p[:, b] = self.root_trans * np.array([1.0, 0.0, 1.0])
            else:
                G[:, b] = G[:, k] @ self.local_R[:, b]
                p[:, b] = p[:, k] + np.einsum("tij,j->ti", G[:, k], self.rest[b] - self.rest[k])
        return p


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction a onto direction b (Rodrigues)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis, c = np.cross(a, b), float(a @ b)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis, s, c = perp / np.linalg.norm(perp), 0.0, -1.0
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + 2 * K @ K
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def _tpose_target(name: str, bone: np.ndarray) -> np.ndarray | None:
    """Where the bone from joint `name` to its one child points in the T-pose, or None (kept)."""
    side = 1.0 if name.startswith("left_") else -1.0
    part = name.split("_", 1)[-1]
    if part in ("shoulder", "elbow"):
        return np.array([side, 0.0, 0.0])
    if part in ("hip", "knee"):
        return np.array([0.0, -1.0, 0.0])
    if part == "ankle":
        return np.array([0.0, bone[1], float(np.hypot(bone[0], bone[2]))])
    return None


def tpose_rotations(rest: np.ndarray) -> np.ndarray:
    """(22, 3, 3) QG: the global rotations that pose the canonical rest joints `rest` (22, 3) into the T-pose."""
    child = {PARENTS[c]: c for c in range(NUM_JOINTS) if PARENTS[c] >= 0 and JOINT_NAMES[PARENTS[c]] != "spine3"
             and JOINT_NAMES[PARENTS[c]] != "pelvis"}
    QG = np.tile(np.eye(3), (NUM_JOINTS, 1, 1))
    for j in range(1, NUM_JOINTS):
        QG[j] = QG[PARENTS[j]]
        if j in child:
            bone = QG[j] @ (rest[child[j]] - rest[j])
            target = _tpose_target(JOINT_NAMES[j], bone)
            if target is not None:
                QG[j] = _min_rotation(bone, target) @ QG[j]
    return QG


def posed_rest(rest: np.ndarray, QG: np.ndarray) -> np.ndarray:
    """(22, 3) the rest joints posed by the global rotations QG (the pelvis stays)."""
    out = rest.copy()
    for j in range(1, NUM_JOINTS):
        k = PARENTS[j]
        out[j] = out[k] + QG[k] @ (rest[j] - rest[k])
    return out


def end_bone_offset(kind: str, joint: int, mesh_vertices: np.ndarray | None, dominant: np.ndarray | None,
                    rest: np.ndarray) -> np.ndarray:
    """Rest offset of an end bone from its parent joint, in the A-pose: to the head's top or the toe tip of the
    mesh's vertices whose strongest influence is `joint` (without a mesh: 10 cm up / 6 cm ahead); the same
    offset, straight up / ahead, in the rig's rest pose."""
    if mesh_vertices is None or dominant is None or not (dominant == joint).any():
        return np.array([0.0, 0.10, 0.0]) if kind == "head_top" else np.array([0.0, 0.0, 0.06])
    v = mesh_vertices[dominant == joint]
    if kind == "head_top":
        return np.array([0.0, float(v[:, 1].max() - rest[joint, 1]), 0.0])
    return np.array([0.0, 0.0, float(v[:, 2].max() - rest[joint, 2])])


def rig_motion(rest: np.ndarray, local_R: np.ndarray, root_trans: np.ndarray, preset: RigPreset | str | None,
               mesh_vertices: np.ndarray | None = None, dominant: np.ndarray | None = None) -> RiggedMotion:
    """The canonical motion (rest (22, 3), local_R (T, 22, 3, 3), root_trans (T, 3)) on a preset's skeleton.

    `mesh_vertices` (V, 3) and `dominant` (V,) (each vertex's strongest canonical joint) size the end bones."""
    preset = preset if isinstance(preset, RigPreset) else rig_preset(preset)
    QG = tpose_rotations(rest) if preset.tpose else np.tile(np.eye(3), (NUM_JOINTS, 1, 1))
    t_rest = posed_rest(rest, QG)
    T = local_R.shape[0]
    # L'_j = QG_k L_j QG_j^T (the module docstring); for the pelvis QG_k is the identity.
    QGk = np.stack([np.eye(3) if k < 0 else QG[k] for k in PARENTS])
    new_local = np.einsum("jab,tjbc,jdc->tjad", QGk, local_R, QG)
    names, parents, joint_of, pos, Rs = [], [], [], [], []
    off = 1 if preset.root else 0
    if preset.root:
        names.append(preset.root), parents.append(-1), joint_of.append(-1)
        pos.append(np.array([rest[0, 0], 0.0, rest[0, 2]])), Rs.append(np.eye(3))
    for j, jn in enumerate(JOINT_NAMES):
        names.append(preset.bone_names[jn])
        parents.append(PARENTS[j] + off if PARENTS[j] >= 0 else (0 if preset.root else -1))
        joint_of.append(j), pos.append(t_rest[j]), Rs.append(QG[j])
    for name, parent, kind in preset.end_bones:
        j = JOINT_INDEX[parent]
        a_off = end_bone_offset(kind, j, mesh_vertices, dominant, rest)
        names.append(name), parents.append(j + off), joint_of.append(-1)
        pos.append(t_rest[j] + a_off), Rs.append(QG[j])
    B = len(names)
    L = np.tile(np.eye(3), (T, B, 1, 1))
    L[:, off:off + NUM_JOINTS] = new_local
    return RiggedMotion(preset, tuple(names), tuple(parents), tuple(joint_of), np.stack(pos), L,
                        np.asarray(root_trans, dtype=np.float64), np.stack(Rs), np.asarray(rest, dtype=np.float64))

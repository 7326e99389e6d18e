"""Animated, skinned glTF 2.0 binary (GLB) export of a recovered motion.

Axes and units: right-handed, +Y up, metres, the character faces +Z and its left is +X (the core's world frame,
so no conversion is needed for the body). Quaternions are XYZW, sign-continuous from frame to frame; times are
seconds from 0 at the motion's fps, one float32 input shared by every channel, LINEAR interpolation.

Node layout (what engines and Blender see):
- `root`: a bone on the floor, parent of the pelvis. It carries the ground-plane trajectory, translation
  (x, 0, z) of the pelvis, and no rotation (the "root motion" bone of game engines).
- `pelvis` .. `right_wrist`: the 22 canonical joints. The pelvis carries its height above the root as a
  translation (0, y, 0) and the world orientation; every other joint carries only its local rotation.
- `body`: the skinned mesh, at the scene root with an identity transform, skinned to `root` + the 22 joints with
  explicit inverse bind matrices (the inverse of each joint's rest-pose global transform).
- `camera`: the recovered camera (OpenCV `x_cam = R x_world + t`, x right, y down, z forward) converted to a glTF
  camera (looks down -Z, +Y up, +X right), animated translation and rotation; the vertical field of view is the
  median of the refined focal lengths (glTF cannot animate it).
- `ground`: an optional floor quad at y = 0 under the trajectory.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from diffopt_core import __version__
from diffopt_core.body.canonical import JOINT_NAMES, NUM_JOINTS
from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.geometry.rotations import rotmat_to_quat
from diffopt_core.io.atomic import write_bytes_atomic
from diffopt_core.io.bvh_writer import check_rotations, checked_motion_arrays
from diffopt_core.io.rigs import RiggedMotion, gltf_node_name, rig_motion

_FLOAT, _UINT, _USHORT, _UBYTE = 5126, 5125, 5123, 5121
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_SKIN_NAMES = {"canonical": "canonical22"}
"""The skin (Blender: the armature) of a rig; others are named after their preset."""
_CV_TO_GLTF_CAMERA = np.diag([1.0, -1.0, -1.0])
"""R_cvcam_from_gltfcam: glTF camera axes (x right, y up, looks down -z) expressed in OpenCV camera axes."""


@dataclass(frozen=True)
class GlbConfig:
    """What goes into the GLB beside the skinned, animated body."""

    include_camera: bool = True
    """Add the recovered camera as an animated camera node."""
    include_ground: bool = True
    """Add a floor quad at y = 0 that covers the root trajectory."""
    ground_margin_m: float = 1.0
    """How far the floor extends beyond the trajectory's bounding box on each side, metres."""
    znear_m: float = 0.01
    """Camera near clipping distance, metres."""
    zfar_m: float = 1000.0
    """Camera far clipping distance, metres."""
    rig: str = "canonical"
    """Skeleton preset (`io.rigs`, `jobspec.RIGS`): bone names, hierarchy and rest pose."""


@dataclass(frozen=True)
class SkinnedMesh:
    """A rest-pose mesh in the body frame (metres) with 4 skin influences per vertex on the canonical joints."""

    vertices: np.ndarray
    """(V, 3) rest-pose vertex positions, the same rest pose as the motion's `rest_joints`."""
    faces: np.ndarray
    """(F, 3) triangle vertex indices, counter-clockwise seen from outside."""
    skin_joints: np.ndarray
    """(V, 4) canonical joint indices (0..21)."""
    skin_weights: np.ndarray
    """(V, 4) non-negative weights."""


def body_mesh_for(motion: Any, body: Any = None) -> SkinnedMesh:
    """The mesh of the motion's body model (`body_for(motion.body_model)` unless given) for its subject shape,
    checked against the motion's rest skeleton."""
    from diffopt_core.body.model import body_for

    body = body or body_for(str(motion.body_model))
    if str(motion.body_model) not in ("", body.name):
        raise FormatError(f"the motion was fitted with body {motion.body_model!r}, not {body.name!r}")
    shape = None if motion.body_shape is None or np.size(motion.body_shape) == 0 else \
        torch.as_tensor(np.asarray(motion.body_shape), dtype=torch.float32)
    with torch.no_grad():
        verts = body.rest_vertices(shape).detach().cpu().numpy().astype(np.float64)
        joints = body.rest_joints(shape).detach().cpu().numpy().astype(np.float64)
    gap = float(np.abs(joints - np.asarray(motion.rest_joints, dtype=np.float64)).max())
    if gap > 0.02:
        raise FormatError(f"the motion's rest_joints differ from the body model's rest joints for its shape by "
                          f"{gap * 100:.1f} cm (limit 2 cm): the mesh would not follow the skeleton")
    return SkinnedMesh(verts, np.asarray(body.faces), np.asarray(body.skin_joints), np.asarray(body.skin_weights))


def export_glb(motion: Any, path: str | Path, mesh: SkinnedMesh | None = None,
               config: GlbConfig = GlbConfig()) -> int:
    """Write `motion` (a `MotionData`) as a GLB at `path`; returns the file size in bytes.

    `mesh` defaults to the canonical body for the motion's shape (`body_mesh_for`).
    """
    data = to_glb_bytes(motion, body_mesh_for(motion) if mesh is None else mesh, config)
    write_bytes_atomic(path, data)
    return len(data)


def to_glb_bytes(motion: Any, mesh: SkinnedMesh, config: GlbConfig = GlbConfig()) -> bytes:
    """The GLB file contents for `motion` skinned onto `mesh`."""
    rest, local_R, trans, fps = checked_motion_arrays(motion, min_frames=2)
    if config.znear_m <= 0 or config.zfar_m <= config.znear_m:
        raise ConfigError(f"camera clip range must satisfy 0 < znear < zfar, got {config.znear_m}, {config.zfar_m}")
    if config.ground_margin_m < 0:
        raise ConfigError(f"ground_margin_m must be >= 0, got {config.ground_margin_m}")
    b = _Builder()
    T = local_R.shape[0]
    times = (np.arange(T, dtype=np.float64) / fps).astype(np.float32)
    t_acc = b.accessor(times[:, None], "SCALAR", minmax=True)

    rig = rig_motion(rest, local_R, trans, config.rig, mesh.vertices, _dominant_joint(mesh))
    B, pelvis = len(rig.names), rig.pelvis
    nodes: list[dict[str, Any]] = []
    for bone, (name, k) in enumerate(zip(rig.names, rig.parents)):
        offset = rig.rest[bone] - (rig.rest[k] if k >= 0 else 0.0)
        node: dict[str, Any] = {"name": gltf_node_name(name), "translation": _f(offset)}
        kids = [c for c in range(B) if rig.parents[c] == bone]
        if kids:
            node["children"] = kids
        nodes.append(node)

    quats = _continuous_quats(rig.local_R)  # (T, B, 4)
    ground_track = np.stack([trans[:, 0], np.zeros(T), trans[:, 2]], axis=-1)
    if rig.parents[pelvis] >= 0:  # a floor root: the ground track on it, the height on the pelvis
        channels = [(0, "translation", ground_track)]
        channels.append((pelvis, "translation", np.stack([np.zeros(T), trans[:, 1], np.zeros(T)], axis=-1)))
    else:
        channels = [(pelvis, "translation", trans)]
    channels += [(b, "rotation", quats[:, b]) for b in range(B) if rig.joint_of[b] >= 0]

    skin_node = len(nodes)
    nodes.append({"name": "body", "mesh": 0, "skin": 0})
    scene_nodes = [0, skin_node]
    bind = rig.bind_matrices()  # the mesh stays bound in the A-pose it was built in: skinning is unchanged
    ibm = np.tile(np.eye(4), (B, 1, 1))
    ibm[:, :3, :3] = bind[:, :3, :3].transpose(0, 2, 1)
    ibm[:, :3, 3] = -np.einsum("bij,bj->bi", ibm[:, :3, :3], bind[:, :3, 3])
    skin = {"name": _SKIN_NAMES.get(rig.preset.name, gltf_node_name(rig.preset.name)), "joints": list(range(B)),
            "skeleton": 0,
            "inverseBindMatrices": b.accessor(ibm.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), "MAT4")}
    bone_of = np.array([rig.joint_of.index(j) for j in range(NUM_JOINTS)])
    materials = [_material("body", (0.62, 0.68, 0.78, 1.0))]
    meshes = [{"name": "body", "primitives": [_skinned_primitive(b, mesh, 0, bone_of)]}]

    gltf: dict[str, Any] = {}
    if config.include_camera:
        cam_node, cam_channels, camera = _camera(motion, T, config)
        nodes.append(cam_node)
        scene_nodes.append(len(nodes) - 1)
        channels += [(len(nodes) - 1, path, values) for path, values in cam_channels]
        gltf["cameras"] = [camera]
    if config.include_ground:
        materials.append(_material("ground", (0.55, 0.55, 0.52, 1.0)))
        meshes.append({"name": "ground", "primitives": [_ground_primitive(b, ground_track, config, 1)]})
        nodes.append({"name": "ground", "mesh": 1})
        scene_nodes.append(len(nodes) - 1)

    samplers, targets = [], []
    for node_index, target_path, values in channels:
        out = b.accessor(np.asarray(values, dtype=np.float32), "VEC4" if target_path == "rotation" else "VEC3")
        targets.append({"sampler": len(samplers), "target": {"node": node_index, "path": target_path}})
        samplers.append({"input": t_acc, "output": out, "interpolation": "LINEAR"})

    gltf.update({
        "asset": {"version": "2.0", "generator": f"diffopt {__version__}",
                  "extras": _metadata(motion, T, fps, rig)},
        "scene": 0,
        "scenes": [{"name": "diffopt", "nodes": scene_nodes}],
        "nodes": nodes, "meshes": meshes, "materials": materials, "skins": [skin],
        "animations": [{"name": "motion", "channels": targets, "samplers": samplers}],
    })
    return b.to_glb(gltf)


def _continuous_quats(R: np.ndarray) -> np.ndarray:
    """(T, ..., 3, 3) -> (T, ..., 4) unit XYZW quaternions, each flipped to the same hemisphere as the last."""
    q = rotmat_to_quat(torch.as_tensor(R, dtype=torch.float64)).numpy()
    for t in range(1, q.shape[0]):
        flip = (q[t] * q[t - 1]).sum(-1) < 0
        q[t][flip] *= -1.0
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _camera(motion: Any, T: int, config: GlbConfig) -> tuple[dict, list[tuple[str, np.ndarray]], dict]:
    cam_R = np.asarray(motion.cam_R, dtype=np.float64)
    cam_t = np.asarray(motion.cam_t, dtype=np.float64)
    K = np.asarray(motion.cam_intrinsics, dtype=np.float64)
    width, height = (float(v) for v in np.asarray(motion.image_size).reshape(2))
    if cam_R.shape != (T, 3, 3) or cam_t.shape != (T, 3) or K.shape != (T, 4):
        raise FormatError(f"camera arrays must be (T,3,3), (T,3), (T,4) with T={T}; got "
                          f"{cam_R.shape}, {cam_t.shape}, {K.shape}")
    if not (width > 0 and height > 0 and np.isfinite(K).all() and (K[:, :2] > 0).all()):
        raise FormatError("camera image_size and focal lengths must be positive and finite")
    if not (np.isfinite(cam_R).all() and np.isfinite(cam_t).all()):
        raise FormatError("cam_R / cam_t hold NaN or Inf values")
    check_rotations("cam_R", cam_R)
    R_world_from_cv = cam_R.transpose(0, 2, 1)
    centre = -np.einsum("tij,tj->ti", R_world_from_cv, cam_t)
    quats = _continuous_quats(R_world_from_cv @ _CV_TO_GLTF_CAMERA)
    fy = float(np.median(K[:, 1]))
    camera = {"name": "camera", "type": "perspective", "perspective": {
        "yfov": float(2.0 * np.arctan(height / (2.0 * fy))), "aspectRatio": width / height,
        "znear": config.znear_m, "zfar": config.zfar_m}}
    node = {"name": "camera", "camera": 0, "translation": _f(centre[0]), "rotation": _f(quats[0]),
            "extras": {"image_size": [int(width), int(height)], "median_intrinsics_fx_fy_cx_cy":
                       _f(np.median(K, axis=0)), "convention": "glTF camera: looks down -Z, +Y up"}}
    return node, [("translation", centre), ("rotation", quats)], camera


def _dominant_joint(mesh: SkinnedMesh) -> np.ndarray:
    """(V,) each vertex's strongest canonical joint."""
    sj, sw = np.asarray(mesh.skin_joints), np.asarray(mesh.skin_weights)
    return sj[np.arange(sj.shape[0]), np.argmax(sw, axis=1)] if sj.ndim == 2 and sj.shape == sw.shape else None


def _skinned_primitive(b: "_Builder", mesh: SkinnedMesh, material: int, bone_of: np.ndarray) -> dict[str, Any]:
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    V = verts.shape[0]
    if verts.ndim != 2 or verts.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or V == 0:
        raise FormatError(f"mesh vertices must be (V, 3) and faces (F, 3), got {verts.shape}, {faces.shape}")
    if faces.min() < 0 or faces.max() >= V:
        raise FormatError(f"mesh faces index vertices outside 0..{V - 1}")
    joints, weights = _clean_skin(np.asarray(mesh.skin_joints), np.asarray(mesh.skin_weights), V, bone_of)
    pos = verts.astype(np.float32)
    attrs = {
        "POSITION": b.accessor(pos, "VEC3", minmax=True, target=_ARRAY_BUFFER),
        "NORMAL": b.accessor(_vertex_normals(verts, faces), "VEC3", target=_ARRAY_BUFFER),
        "JOINTS_0": b.accessor(joints, "VEC4", target=_ARRAY_BUFFER),
        "WEIGHTS_0": b.accessor(weights, "VEC4", target=_ARRAY_BUFFER),
    }
    idx = faces.reshape(-1, 1).astype(np.uint16 if V < 65535 else np.uint32)
    return {"attributes": attrs, "indices": b.accessor(idx, "SCALAR", target=_ELEMENT_ARRAY_BUFFER),
            "material": material, "mode": 4}


def _clean_skin(joints: np.ndarray, weights: np.ndarray, V: int,
                bone_of: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Canonical (V,4) influences -> glTF JOINTS_0 (skin indices: `bone_of[j]` for canonical joint j, default
    j + 1 after the root bone) and WEIGHTS_0.

    Negative weights are dropped, a joint repeated in a vertex is merged, weights are renormalised to sum to 1,
    unused slots get joint 0 with weight 0, and a vertex with no weight at all follows the pelvis.
    """
    if joints.shape != (V, 4) or weights.shape != (V, 4):
        raise FormatError(f"skin joints and weights must both be ({V}, 4), got {joints.shape}, {weights.shape}")
    if joints.min() < 0 or joints.max() >= NUM_JOINTS or not np.isfinite(weights).all():
        raise FormatError(f"skin joints must be canonical indices 0..{NUM_JOINTS - 1} with finite weights")
    dense = np.zeros((V, NUM_JOINTS + 1))
    np.add.at(dense, (np.repeat(np.arange(V), 4), joints.reshape(-1) + 1), np.clip(weights, 0, None).reshape(-1))
    dense[dense.sum(1) <= 0, 1] = 1.0
    order = np.argsort(-dense, axis=1, kind="stable")[:, :4]
    w = np.take_along_axis(dense, order, axis=1)
    w = w / w.sum(1, keepdims=True)
    w[w < 1e-6] = 0.0
    w = (w / w.sum(1, keepdims=True)).astype(np.float32)
    # float32 rounding: put the remainder on the largest weight so each row sums to 1 to ~1e-7
    w[:, 0] += np.float32(1.0) - w.sum(1, dtype=np.float32)
    skin_index = np.concatenate([[0], np.arange(1, NUM_JOINTS + 1) if bone_of is None else bone_of])
    j = np.where(w > 0, skin_index[order], 0).astype(np.uint8)
    return j, w


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(verts)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 1e-12, n / np.maximum(length, 1e-12), np.array([0.0, 1.0, 0.0]))
    return (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)


def _ground_primitive(b: "_Builder", track: np.ndarray, config: GlbConfig, material: int) -> dict[str, Any]:
    lo = track.min(0) - config.ground_margin_m
    hi = track.max(0) + config.ground_margin_m
    quad = np.array([[lo[0], 0, lo[2]], [hi[0], 0, lo[2]], [hi[0], 0, hi[2]], [lo[0], 0, hi[2]]], np.float32)
    normals = np.tile(np.array([[0.0, 1.0, 0.0]], np.float32), (4, 1))
    idx = np.array([0, 2, 1, 0, 3, 2], np.uint16)[:, None]  # counter-clockwise seen from +Y
    return {"attributes": {"POSITION": b.accessor(quad, "VEC3", minmax=True, target=_ARRAY_BUFFER),
                           "NORMAL": b.accessor(normals, "VEC3", target=_ARRAY_BUFFER)},
            "indices": b.accessor(idx, "SCALAR", target=_ELEMENT_ARRAY_BUFFER), "material": material, "mode": 4}


def _material(name: str, rgba: tuple[float, float, float, float]) -> dict[str, Any]:
    return {"name": name, "pbrMetallicRoughness": {"baseColorFactor": list(rgba), "metallicFactor": 0.0,
                                                   "roughnessFactor": 0.8}}


def _metadata(motion: Any, T: int, fps: float, rig: RiggedMotion) -> dict[str, Any]:
    root = rig.preset.root
    return {
        "fps": fps, "frames": T, "duration_s": (T - 1) / fps, "up_axis": "Y", "forward_axis": "+Z",
        "units": "m", "handedness": "right",
        "coordinate_frame": "world: gravity-aligned (+Y up), origin at the first frame's pelvis projected to the "
                            "ground, first heading along +Z",
        "body_model": str(getattr(motion, "body_model", "")),
        "body_shape": [float(v) for v in np.asarray(getattr(motion, "body_shape", []), dtype=np.float64).ravel()],
        "joint_names": list(JOINT_NAMES),
        "root_bone": f"{root} (pelvis projected to the floor)" if root else f"none: {rig.names[rig.pelvis]} carries "
                                                                            "the world translation",
        "rig": rig.preset.name, "rest_pose": "T-pose" if rig.preset.tpose else "A-pose (the body model's)",
        "bone_names": {gltf_node_name(n): n for n in rig.names},
        "bone_joints": {gltf_node_name(n): JOINT_NAMES[j] for n, j in zip(rig.names, rig.joint_of) if j >= 0},
        "prior_used": bool(getattr(motion, "prior_used", False)),
        "software_version": str(getattr(motion, "software_version", "")), "exporter": f"diffopt {__version__}",
        "blender": "import with scripts/blender_import.py: the scene at `fps`, its range the clip, keys on frames",
    }


def _f(v: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=np.float64).ravel()]


class _Builder:
    """Packs arrays into one binary buffer (4-byte aligned views) and records bufferViews/accessors."""

    _TYPES = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint32): _UINT, np.dtype(np.uint16): _USHORT,
              np.dtype(np.uint8): _UBYTE}

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def accessor(self, arr: np.ndarray, kind: str, minmax: bool = False, target: int | None = None) -> int:
        arr = np.ascontiguousarray(arr)
        raw = arr.tobytes()
        view: dict[str, Any] = {"buffer": 0, "byteOffset": self.size, "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.chunks.append(raw + b"\x00" * (-len(raw) % 4))
        self.size += len(self.chunks[-1])
        self.views.append(view)
        acc: dict[str, Any] = {"bufferView": len(self.views) - 1, "componentType": self._TYPES[arr.dtype],
                               "count": int(arr.shape[0]), "type": kind}
        if minmax:
            acc["min"] = [float(v) for v in arr.min(0)]
            acc["max"] = [float(v) for v in arr.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def to_glb(self, gltf: dict[str, Any]) -> bytes:
        binary = b"".join(self.chunks)
        gltf = {**gltf, "buffers": [{"byteLength": len(binary)}], "bufferViews": self.views,
                "accessors": self.accessors}
        js = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(binary)
        return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
                + struct.pack("<I4s", len(binary), b"BIN\x00") + binary)

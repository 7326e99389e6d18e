"""BVH export of a recovered motion on the canonical 22-joint skeleton.

Units: **centimetres** (the customary BVH unit; Blender imports it with `global_scale=0.01`). Axes: the core's
world, right-handed, +Y up, the body faces +Z, left is +X. Angles in degrees; every joint declares
`Zrotation Xrotation Yrotation`, so a local rotation is R = Rz @ Rx @ Ry. The ROOT is the pelvis, with
`Xposition Yposition Zposition` first: the pelvis position in the world. The ROOT OFFSET is 0, so readers that
add the position channels to it and readers that replace it agree. The rest pose (all angles 0) is the body's
rest pose (the A-pose); End Sites extend the head, hands and feet.

BVH has no comment syntax that common readers accept (Blender's importer needs `HIERARCHY` on the first line), so
the units and the rest of the metadata go into a JSON file beside it (`<name>.bvh.json`) and into docs/exports.md.
"""

from __future__ import annotations

import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from diffopt_core import __version__
from diffopt_core.body.canonical import JOINT_NAMES, NUM_JOINTS
from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.io.atomic import write_bytes_atomic
from diffopt_core.io.rigs import rig_motion, rig_preset
from diffopt_core.jobspec import MAX_FPS

UNITS_PER_METRE = {"cm": 100.0, "m": 1.0}
_END_SITE_FRACTION = {"head": 1.0, "left_wrist": 0.7, "right_wrist": 0.7, "left_foot": 0.6, "right_foot": 0.6}
"""End Site offset as a fraction of the joint's own bone (parent -> joint), continuing in the same direction."""


@dataclass(frozen=True)
class BvhConfig:
    """How the BVH is written."""

    units: str = "cm"
    """Length unit of OFFSETs and positions: "cm" (default, customary) or "m"."""
    decimals: int = 4
    """Digits after the decimal point for every value (4 in cm is 1 micrometre)."""
    sidecar: bool = True
    """Also write `<name>.bvh.json` with units, fps, axes and the body model."""
    rig: str = "canonical"
    """Skeleton preset (`io.rigs`, `jobspec.RIGS`): joint names, hierarchy and rest pose (the floor root bone,
    where a preset has one, is left out: the BVH ROOT is always the pelvis)."""
    tpose_frame: bool = False
    """Write the rest pose (all angles 0, the pelvis at its rest height above the first frame's ground point) as
    frame 0; the motion then starts at frame 1."""


def export_bvh(motion: Any, path: str | Path, config: BvhConfig = BvhConfig(), mesh: Any = None) -> int:
    """Write `motion` (a `MotionData`) as BVH at `path` (and its JSON sidecar); returns the BVH size in bytes.
    `mesh` (an `io.glb.SkinnedMesh`) sizes a rig's end bones (Mixamo's HeadTop_End, Toe_End) as in the GLB."""
    text = to_bvh_text(motion, config, mesh)
    path = Path(path)
    write_bytes_atomic(path, text.encode("ascii"))
    if config.sidecar:
        meta = bvh_metadata(motion, config)
        write_bytes_atomic(path.with_name(path.name + ".json"), (json.dumps(meta, indent=2) + "\n").encode())
    return len(text)


def bvh_metadata(motion: Any, config: BvhConfig = BvhConfig()) -> dict[str, Any]:
    """What a BVH file cannot say about itself."""
    T = int(np.asarray(motion.root_trans).shape[0])
    preset = rig_preset(config.rig)
    return {
        "format": "BVH", "units": config.units, "units_per_metre": UNITS_PER_METRE[config.units],
        "fps": float(motion.fps), "frames": T + int(config.tpose_frame), "frame_time_s": 1.0 / float(motion.fps),
        "rig": preset.name, "tpose_frame": config.tpose_frame, "motion_first_frame": int(config.tpose_frame),
        "up_axis": "Y", "forward_axis": "+Z", "left_axis": "+X", "handedness": "right",
        "euler_order": "ZXY (R = Rz @ Rx @ Ry), degrees", "root": "pelvis, position channels = world position",
        "rest_pose": "T-pose" if preset.tpose else
                     "the body model's rest pose (A-pose for anny-canonical-22, T-pose for SMPL-built bodies)",
        "coordinate_frame": "world: gravity-aligned (+Y up), origin at the first frame's pelvis projected to the "
                            "ground, first heading along +Z",
        "body_model": str(getattr(motion, "body_model", "")),
        "software_version": str(getattr(motion, "software_version", "")), "exporter": f"diffopt {__version__}",
    }


def to_bvh_text(motion: Any, config: BvhConfig = BvhConfig(), mesh: Any = None) -> str:
    """The BVH file contents for `motion` (`mesh`: see `export_bvh`)."""
    if config.units not in UNITS_PER_METRE:
        raise ConfigError(f"BVH units must be one of {sorted(UNITS_PER_METRE)}, got {config.units!r}")
    if not 1 <= config.decimals <= 9:
        raise ConfigError(f"BVH decimals must be in 1..9, got {config.decimals}")
    rest, local_R, trans, fps = checked_motion_arrays(motion)
    dominant = None if mesh is None else np.asarray(mesh.skin_joints)[
        np.arange(len(mesh.skin_joints)), np.argmax(np.asarray(mesh.skin_weights), axis=1)]
    rig = rig_motion(rest, local_R, trans, config.rig, None if mesh is None else np.asarray(mesh.vertices),
                     dominant)
    scale = UNITS_PER_METRE[config.units]
    fmt = f"{{:.{config.decimals}f}}"
    out = io.StringIO()
    out.write("HIERARCHY\n")
    _write_joint(out, rig, rig.pelvis, rig.rest * scale, 0, fmt)
    rot = rig.local_R
    if config.tpose_frame:
        rot = np.concatenate([np.tile(np.eye(3), (1, rot.shape[1], 1, 1)), rot])
        trans = np.concatenate([[[trans[0, 0], rig.rest[rig.pelvis, 1], trans[0, 2]]], trans])
    T = rot.shape[0]
    out.write(f"MOTION\nFrames: {T}\nFrame Time: {1.0 / fps:.9f}\n")
    angles = _zxy_degrees(rot)  # (T, B, 3)
    order = _depth_first(rig)
    values = np.concatenate([trans * scale, angles[:, order].reshape(T, -1)], axis=1)
    values = np.round(values, config.decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    np.savetxt(out, values, fmt=f"%.{config.decimals}f", delimiter=" ")
    return out.getvalue()


def checked_motion_arrays(motion: Any, min_frames: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """rest_joints (22,3), local_rotmats (T,22,3,3), root_trans (T,3) as float64 and fps, or a FormatError."""
    rest = np.asarray(motion.rest_joints, dtype=np.float64)
    local_R = np.asarray(motion.local_rotmats, dtype=np.float64)
    trans = np.asarray(motion.root_trans, dtype=np.float64)
    fps = float(motion.fps)
    if rest.shape != (NUM_JOINTS, 3):
        raise FormatError(f"rest_joints must have shape ({NUM_JOINTS}, 3), got {rest.shape}")
    if local_R.ndim != 4 or local_R.shape[1:] != (NUM_JOINTS, 3, 3):
        raise FormatError(f"local_rotmats must have shape (T, {NUM_JOINTS}, 3, 3), got {local_R.shape}")
    if local_R.shape[0] < min_frames:
        raise FormatError(f"this export needs at least {min_frames} frames, got {local_R.shape[0]}")
    if trans.shape != (local_R.shape[0], 3):
        raise FormatError(f"root_trans must have shape ({local_R.shape[0]}, 3), got {trans.shape}")
    if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise FormatError(f"fps must be in (0, {MAX_FPS:g}], got {fps}")
    for name, arr in (("rest_joints", rest), ("local_rotmats", local_R), ("root_trans", trans)):
        if not np.isfinite(arr).all():
            raise FormatError(f"{name} holds NaN or Inf values")
    check_rotations("local_rotmats", local_R)
    return rest, local_R, trans, fps


def check_rotations(name: str, R: np.ndarray, tol: float = 1e-3) -> None:
    """FormatError unless every (3, 3) matrix in R is a rotation: |R^T R - I| <= tol and det > 0."""
    gap = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
    bad = np.flatnonzero((gap > tol) | (np.linalg.det(R) <= 0).reshape(gap.shape))
    if bad.size:
        raise FormatError(f"{name}: {bad.size} matrices are not rotations (|R^T R - I| > {tol} or det <= 0), "
                          f"first at flat index {int(bad[0])}")


def _zxy_degrees(R: np.ndarray) -> np.ndarray:
    """(T, J, 3, 3) -> (T, J, 3) Z, X, Y angles in degrees with R = Rz Rx Ry, unwrapped along time."""
    T, J = R.shape[:2]
    with warnings.catch_warnings():
        # scipy warns at gimbal lock (X = +-90 deg) and sets the last angle to 0; the rotation is still exact.
        warnings.simplefilter("ignore", UserWarning)
        ang = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True).reshape(T, J, 3)
    return np.unwrap(ang, period=360.0, axis=0)


def _depth_first(rig: Any) -> list[int]:
    """The bones with channels (the joints), in the file's depth-first order from the pelvis."""
    order: list[int] = []

    def visit(b: int) -> None:
        order.append(b)
        for c in _children(rig, b):
            visit(c)

    visit(rig.pelvis)
    return order


def _children(rig: Any, b: int) -> list[int]:
    """The joint bones under bone b (end bones are End Sites)."""
    return [c for c, k in enumerate(rig.parents) if k == b and rig.joint_of[c] >= 0]


def _write_joint(out: io.StringIO, rig: Any, b: int, rest: np.ndarray, depth: int, fmt: str) -> None:
    pad = "  " * depth
    j, k = rig.joint_of[b], rig.parents[b]
    offset = np.zeros(3) if b == rig.pelvis else rest[b] - rest[k]
    head = "ROOT" if b == rig.pelvis else "JOINT"
    out.write(f"{pad}{head} {rig.names[b]}\n{pad}{{\n")
    out.write(f"{pad}  OFFSET {' '.join(fmt.format(v + 0.0) for v in offset)}\n")
    chans = "Zrotation Xrotation Yrotation"
    out.write(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {chans}\n" if b == rig.pelvis else
              f"{pad}  CHANNELS 3 {chans}\n")
    kids = _children(rig, b)
    for c in kids:
        _write_joint(out, rig, c, rest, depth + 1, fmt)
    if not kids:
        ends = [c for c, p in enumerate(rig.parents) if p == b]
        end = rest[ends[0]] - rest[b] if ends else \
            _END_SITE_FRACTION.get(JOINT_NAMES[j], 0.5) * (rest[b] - rest[k])
        out.write(f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {' '.join(fmt.format(v + 0.0) for v in end)}\n"
                  f"{pad}  }}\n")
    out.write(f"{pad}}}\n")

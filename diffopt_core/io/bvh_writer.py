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
from diffopt_core.body.canonical import JOINT_NAMES, NUM_JOINTS, PARENTS
from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.io.atomic import write_bytes_atomic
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


def export_bvh(motion: Any, path: str | Path, config: BvhConfig = BvhConfig()) -> int:
    """Write `motion` (a `MotionData`) as BVH at `path` (and its JSON sidecar); returns the BVH size in bytes."""
    text = to_bvh_text(motion, config)
    path = Path(path)
    write_bytes_atomic(path, text.encode("ascii"))
    if config.sidecar:
        meta = bvh_metadata(motion, config)
        write_bytes_atomic(path.with_name(path.name + ".json"), (json.dumps(meta, indent=2) + "\n").encode())
    return len(text)


def bvh_metadata(motion: Any, config: BvhConfig = BvhConfig()) -> dict[str, Any]:
    """What a BVH file cannot say about itself."""
    T = int(np.asarray(motion.root_trans).shape[0])
    return {
        "format": "BVH", "units": config.units, "units_per_metre": UNITS_PER_METRE[config.units],
        "fps": float(motion.fps), "frames": T, "frame_time_s": 1.0 / float(motion.fps),
        "up_axis": "Y", "forward_axis": "+Z", "left_axis": "+X", "handedness": "right",
        "euler_order": "ZXY (R = Rz @ Rx @ Ry), degrees", "root": "pelvis, position channels = world position",
        "rest_pose": "the body model's rest pose (A-pose for anny-canonical-22, T-pose for SMPL-built bodies)",
        "coordinate_frame": "world: gravity-aligned (+Y up), origin at the first frame's pelvis projected to the "
                            "ground, first heading along +Z",
        "body_model": str(getattr(motion, "body_model", "")),
        "software_version": str(getattr(motion, "software_version", "")), "exporter": f"diffopt {__version__}",
    }


def to_bvh_text(motion: Any, config: BvhConfig = BvhConfig()) -> str:
    """The BVH file contents for `motion`."""
    if config.units not in UNITS_PER_METRE:
        raise ConfigError(f"BVH units must be one of {sorted(UNITS_PER_METRE)}, got {config.units!r}")
    if not 1 <= config.decimals <= 9:
        raise ConfigError(f"BVH decimals must be in 1..9, got {config.decimals}")
    rest, local_R, trans, fps = checked_motion_arrays(motion)
    scale = UNITS_PER_METRE[config.units]
    fmt = f"{{:.{config.decimals}f}}"
    out = io.StringIO()
    out.write("HIERARCHY\n")
    _write_joint(out, 0, rest * scale, 0, fmt)
    T = local_R.shape[0]
    out.write(f"MOTION\nFrames: {T}\nFrame Time: {1.0 / fps:.9f}\n")
    angles = _zxy_degrees(local_R)  # (T, 22, 3)
    order = _depth_first()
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


def _depth_first() -> list[int]:
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in _children(j):
            visit(c)

    visit(0)
    return order


def _children(j: int) -> list[int]:
    return [c for c in range(NUM_JOINTS) if PARENTS[c] == j]


def _write_joint(out: io.StringIO, j: int, rest: np.ndarray, depth: int, fmt: str) -> None:
    pad = "  " * depth
    offset = np.zeros(3) if j == 0 else rest[j] - rest[PARENTS[j]]
    head = "ROOT" if j == 0 else "JOINT"
    out.write(f"{pad}{head} {JOINT_NAMES[j]}\n{pad}{{\n")
    out.write(f"{pad}  OFFSET {' '.join(fmt.format(v + 0.0) for v in offset)}\n")
    chans = "Zrotation Xrotation Yrotation"
    out.write(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {chans}\n" if j == 0 else
              f"{pad}  CHANNELS 3 {chans}\n")
    kids = _children(j)
    for c in kids:
        _write_joint(out, c, rest, depth + 1, fmt)
    if not kids:
        end = _END_SITE_FRACTION.get(JOINT_NAMES[j], 0.5) * (rest[j] - rest[PARENTS[j]])
        out.write(f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {' '.join(fmt.format(v + 0.0) for v in end)}\n"
                  f"{pad}  }}\n")
    out.write(f"{pad}}}\n")




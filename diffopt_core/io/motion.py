"""`motion.npz`, the result of a fit (docs/motion.md). NumPy only.

World: right-handed, +Y up, metres, gravity along -Y, origin at the first frame's pelvis projected to the ground.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from diffopt_core.body.canonical import JOINT_NAMES, NUM_JOINTS, PARENTS
from diffopt_core.errors import FormatError
from diffopt_core.io.atomic import save_npz_atomic

FORMAT_VERSION = 1
_ARRAYS = ("local_rotmats", "root_trans", "rest_joints", "joints_world", "cam_R", "cam_t", "cam_intrinsics",
           "image_size", "body_shape")


@dataclass
class MotionData:
    """A recovered motion and the refined camera, T frames at `fps`."""

    fps: float
    local_rotmats: np.ndarray  # (T, 22, 3, 3); [:, 0] = R_world_from_pelvis
    root_trans: np.ndarray  # (T, 3)
    rest_joints: np.ndarray  # (22, 3)
    joints_world: np.ndarray  # (T, 22, 3)
    cam_R: np.ndarray  # (T, 3, 3) R_cam_from_world
    cam_t: np.ndarray  # (T, 3)
    cam_intrinsics: np.ndarray  # (T, 4)
    image_size: np.ndarray  # (2,)
    body_model: str
    body_shape: np.ndarray  # (S,)
    prior_used: bool
    config_json: str
    software_version: str

    @property
    def num_frames(self) -> int:
        return int(self.root_trans.shape[0])

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.asarray(getattr(self, k)) for k in _ARRAYS}
        out.update(
            format_version=np.int64(FORMAT_VERSION), fps=np.float64(self.fps), num_frames=np.int64(self.num_frames),
            joint_names=np.array(JOINT_NAMES), parents=np.array(PARENTS, dtype=np.int64),
            body_model=np.str_(self.body_model), up_axis=np.str_("Y"), units=np.str_("m"),
            prior_used=np.bool_(self.prior_used), config_json=np.str_(self.config_json),
            software_version=np.str_(self.software_version),
        )
        return out


def save_motion(motion: MotionData, path: str | Path) -> None:
    """Write atomically: a reader never sees a half-written file."""
    save_npz_atomic(path, motion.to_arrays())


def load_motion(path: str | Path) -> MotionData:
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as data:
            d = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise FormatError(f"not a readable motion archive ({exc})", path=str(p)) from None
    missing = [k for k in (*_ARRAYS, "fps", "body_model") if k not in d]
    if missing:
        raise FormatError(f"missing keys {missing}", path=str(p))
    if int(d.get("format_version", FORMAT_VERSION)) != FORMAT_VERSION:
        raise FormatError(f"format_version {int(d['format_version'])} is not {FORMAT_VERSION}", path=str(p))
    T = d["root_trans"].shape[0]
    if d["local_rotmats"].shape != (T, NUM_JOINTS, 3, 3) or d["joints_world"].shape != (T, NUM_JOINTS, 3):
        raise FormatError(f"inconsistent shapes: local_rotmats {d['local_rotmats'].shape}, "
                          f"joints_world {d['joints_world'].shape}, root_trans {d['root_trans'].shape}", path=str(p))
    return MotionData(
        fps=float(d["fps"]), **{k: d[k] for k in _ARRAYS}, body_model=str(d["body_model"]),
        prior_used=bool(d.get("prior_used", False)), config_json=str(d.get("config_json", "{}")),
        software_version=str(d.get("software_version", "")),
    )

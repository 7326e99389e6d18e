"""Benchmark clips: reading a mocap file onto the canonical joints, naming it, and choosing segments.

A clip's name is its path relative to the shared mocap folder (`.../shared/data/mocap/`), e.g.
`bandai/dataset-2/dataset-2_walk_active_003.bvh.gz`, the same naming the prior's training archive and its
held-out list use; a file elsewhere is named by its path as given. Segments are in frames at the scenario fps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from diffopt_core.eval.ground_truth import MocapClip, resample
from diffopt_core.mocap.retarget import load_clip


def clip_name(path: str | Path) -> str:
    """The path below the last `mocap/` folder, or the path as given."""
    parts = Path(path).as_posix().split("/")
    if "mocap" in parts:
        i = len(parts) - 1 - parts[::-1].index("mocap")
        return "/".join(parts[i + 1:])
    return Path(path).as_posix()


def load_mocap_clip(path: str | Path) -> MocapClip:
    """Read a BVH (plain or .gz) or ASF/AMC clip and retarget it (`diffopt_core.mocap.retarget.load_clip`)."""
    clip = load_clip(path)
    return MocapClip(name=clip_name(path), fps=float(clip.fps), joints=np.asarray(clip.joints, dtype=np.float64))


@dataclass(frozen=True)
class Segment:
    """Frames [start, start + length) of a clip, at the scenario fps."""

    clip: MocapClip
    start: int
    length: int


def most_dynamic_start(joints: np.ndarray, length: int) -> int:
    """Start of the `length`-frame window whose pelvis travels furthest (the clip's most global-motion part)."""
    step = np.r_[0.0, np.linalg.norm(np.diff(joints[:, 0], axis=0), axis=-1)]
    c = np.cumsum(step)
    travel = c[length - 1:] - c[: c.size - length + 1]
    return int(np.argmax(travel))


def segments(clip: MocapClip, fps: float, protocol: str, trimmed_len: int = 100,
             max_frames: int | None = None) -> list[Segment]:
    """The benchmark segment of a clip: `trimmed` = its most dynamic 100 frames (clips shorter than that are
    used whole), `untrimmed` = the whole clip from its first frame; both capped at `max_frames`."""
    n = resample(clip.joints, clip.fps, fps).shape[0]
    if protocol == "trimmed":
        length = min(trimmed_len, n, max_frames or n)
        joints = resample(clip.joints, clip.fps, fps)
        return [Segment(clip, most_dynamic_start(joints, length), length)]
    if protocol == "untrimmed":
        return [Segment(clip, 0, min(n, max_frames or n))]
    raise ValueError(f"protocol must be 'trimmed' or 'untrimmed', got {protocol!r}")

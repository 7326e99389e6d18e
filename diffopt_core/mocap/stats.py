"""Per-skeleton summary of a training archive (what docs/mocap.md quotes): clips, hours, proportions, floor.

Lengths in metres; heights are y above the archive's floor (y = 0); medians over all frames of a skeleton group.
`skate` is the fraction of grounded foot-joint frames that slide (prior.stats.foot_skating, mean over clips) and
`bone_cv` the mean over bones of std/mean of the length over time (prior.stats.bone_length_cv, mean over clips).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from diffopt_core.body.canonical import JOINT_INDEX as J
from diffopt_core.errors import FormatError
from diffopt_core.prior.stats import bone_length_cv, foot_skating


def archive_stats(path: Path) -> list[dict[str, float | int | str]]:
    """One row per `clip_skeletons` value of the npz at `path`."""
    try:
        d = np.load(path)
        joints, offsets, skels, fps = d["joints"], d["clip_offsets"], d["clip_skeletons"], float(d["fps"])
    except (OSError, KeyError, ValueError) as exc:
        raise FormatError(f"not a mocap archive: {exc}", str(path)) from exc
    rows = []
    for skel in sorted(set(skels.tolist())):
        idx = np.flatnonzero(skels == skel)
        clips = [joints[offsets[i]:offsets[i + 1]].astype(np.float64) for i in idx]
        x = np.concatenate(clips)
        bone = lambda a, b: float(np.median(np.linalg.norm(x[:, J[a]] - x[:, J[b]], axis=1)))  # noqa: E731
        rows.append({
            "skeleton": skel, "clips": int(len(idx)), "hours": len(x) / fps / 3600.0,
            "femur": bone("left_knee", "left_hip"), "shin": bone("left_ankle", "left_knee"),
            "hip_width": bone("left_hip", "right_hip"), "pelvis_to_neck": bone("neck", "pelvis"),
            "pelvis_height": float(np.median(x[:, 0, 1])), "head_height": float(np.median(x[:, J["head"], 1])),
            "foot_p5": float(np.percentile(x[:, [J["left_foot"], J["right_foot"]], 1], 5)),
            "skate": float(np.nanmean([foot_skating(c, fps)[1] for c in clips])),
            "bone_cv": float(np.mean([bone_length_cv(c) for c in clips])),
        })
    return rows


def format_stats(rows: list[dict[str, float | int | str]]) -> str:
    """A Markdown table of `archive_stats` rows."""
    keys = list(rows[0]) if rows else []
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    return "\n".join(lines)

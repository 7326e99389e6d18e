"""Mocap file -> canonical 22 joints (T, 22, 3): metres, +Y up, floor at y = 0, the source's own yaw kept.

The skeleton is recognised from its joint names (`joint_maps.SKELETON_MAPS`), never from the path. The floor is
put FOOT_REST_HEIGHT below the 5th percentile of the two foot (toe-base) joints' heights, the same rule the
fit uses, so a standing canonical body has its soles on y = 0. A leading frame from which the root jumps faster
than `RetargetConfig.max_root_speed` (iClone's prepended T-pose) is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from diffopt_core.body.canonical import JOINT_INDEX, NUM_JOINTS
from diffopt_core.errors import FormatError
from diffopt_core.io import asfamc, bvh
from diffopt_core.mocap.joint_maps import (
    COLLAR_WEIGHTS,
    FOOT_REST_HEIGHT,
    PELVIS_FRACTION,
    SKELETON_MAPS,
    SPINE_FRACTIONS,
    SkeletonMap,
)

CMU_AMC_FPS = 120.0
"""AMC files store no frame rate; CMU's is 120 fps."""


@dataclass(frozen=True)
class RetargetConfig:
    """Options of `load_clip`."""

    floor_quantile: float = 0.05
    """Quantile of the foot joints' heights taken as standing height (FOOT_REST_HEIGHT above the floor)."""
    max_root_speed: float = 15.0
    """m/s; a root jump faster than this out of a leading frame marks it as a prepended pose to drop."""
    max_leading_drop: int = 3
    """At most this many leading frames are dropped."""


@dataclass(frozen=True)
class RetargetedClip:
    """One mocap clip on the canonical joints."""

    path: str
    """Source file."""
    skeleton: str
    """Skeleton group id from `SkeletonMap.name`."""
    licence_group: str
    """'bandai' or 'cmu'."""
    joints: np.ndarray
    """(T, 22, 3) float64 metres, +Y up, floor at y = 0."""
    fps: float
    """Frames per second of `joints`."""
    dropped_leading: int
    """Leading frames dropped as discontinuous."""


def detect_skeleton(names: tuple[str, ...] | list[str], path: str = "<motion>") -> SkeletonMap:
    """The unique `SkeletonMap` whose signature names all occur in `names`."""
    have = set(names)
    hits = [m for m in SKELETON_MAPS if have.issuperset(m.signature)]
    if len(hits) != 1:
        what = "no known skeleton" if not hits else f"ambiguous skeleton ({', '.join(m.name for m in hits)})"
        raise FormatError(f"{what} matches joints {sorted(have)[:8]}...; known: "
                          f"{', '.join(m.name for m in SKELETON_MAPS)}", path)
    missing = [n for n in hits[0].source_names() if n not in have]
    if missing:
        raise FormatError(f"skeleton {hits[0].name!r} lacks joints {missing}", path)
    return hits[0]


def _along_chain(points: np.ndarray, fractions: tuple[float, ...]) -> list[np.ndarray]:
    """(T, K, 3) polyline per frame -> one (T, 3) point per arc-length fraction."""
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)  # (T, K-1)
    cum = np.concatenate((np.zeros((len(points), 1)), np.cumsum(seg, axis=1)), axis=1)
    out = []
    for f in fractions:
        s = f * cum[:, -1:]
        k = np.clip((cum[:, 1:-1] < s).sum(axis=1), 0, points.shape[1] - 2)  # segment index per frame
        rows = np.arange(len(points))
        a, b = points[rows, k], points[rows, k + 1]
        w = (s[:, 0] - cum[rows, k]) / np.maximum(seg[rows, k], 1e-9)
        out.append(a + np.clip(w, 0.0, 1.0)[:, None] * (b - a))
    return out


def map_to_canonical(world: np.ndarray, names: tuple[str, ...], smap: SkeletonMap) -> np.ndarray:
    """(T, J, 3) source world positions in metres -> (T, 22, 3) canonical joints (see joint_maps)."""
    idx = {n: i for i, n in enumerate(names)}
    src = lambda n: world[:, idx[n]]  # noqa: E731
    out = np.zeros((world.shape[0], NUM_JOINTS, 3))
    for side, table in (("left", smap.left), ("right", smap.right)):
        for part, name in table.items():
            out[:, JOINT_INDEX[f"{side}_{part}"]] = src(name)
    out[:, JOINT_INDEX["neck"]] = neck = src(smap.neck)
    out[:, JOINT_INDEX["head"]] = src(smap.head)
    mid = 0.5 * (out[:, JOINT_INDEX["left_hip"]] + out[:, JOINT_INDEX["right_hip"]])
    out[:, JOINT_INDEX["pelvis"]] = pelvis = mid + PELVIS_FRACTION * (neck - mid)
    chain = np.stack([pelvis] + [src(n) for n in smap.spine_chain] + [neck], axis=1)
    for name, p in zip(("spine1", "spine2", "spine3"), _along_chain(chain, SPINE_FRACTIONS)):
        out[:, JOINT_INDEX[name]] = p
    w0, w1, w2 = COLLAR_WEIGHTS
    for side in ("left", "right"):
        out[:, JOINT_INDEX[f"{side}_collar"]] = (w0 * out[:, JOINT_INDEX["spine3"]] + w1 * neck
                                                 + w2 * out[:, JOINT_INDEX[f"{side}_shoulder"]])
    return out


def floor_height(joints: np.ndarray, quantile: float = 0.05) -> float:
    """Height of the floor under (T, 22, 3) joints: FOOT_REST_HEIGHT below the foot joints' `quantile`."""
    feet = joints[:, [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]], 1]
    return float(np.quantile(feet, quantile)) - FOOT_REST_HEIGHT


def leading_discontinuity(joints: np.ndarray, fps: float, cfg: RetargetConfig) -> int:
    """Number of leading frames to drop: each is followed by a pelvis jump above `cfg.max_root_speed`."""
    n = 0
    while n < min(cfg.max_leading_drop, len(joints) - 2):
        jump = np.linalg.norm(joints[n + 1, 0] - joints[n, 0]) * fps
        if jump <= cfg.max_root_speed:
            break
        n += 1
    return n


def _finish(path: str, smap: SkeletonMap, world: np.ndarray, names: tuple[str, ...], fps: float,
            cfg: RetargetConfig) -> RetargetedClip:
    if world.shape[0] < 2:
        raise FormatError(f"need at least 2 frames, found {world.shape[0]}", path)
    joints = map_to_canonical(world, names, smap)
    if not np.isfinite(joints).all():
        raise FormatError("forward kinematics produced non-finite positions", path)
    drop = leading_discontinuity(joints, fps, cfg)
    joints = joints[drop:]
    joints[..., 1] -= floor_height(joints, cfg.floor_quantile)
    return RetargetedClip(path=path, skeleton=smap.name, licence_group=smap.licence_group, joints=joints,
                          fps=fps, dropped_leading=drop)


def find_asf(amc_path: Path) -> Path:
    """The ASF beside an AMC: `<subject>.asf` for `<subject>_<trial>.amc[.gz]`, else the only .asf there."""
    subject = amc_path.name.split("_")[0]
    for cand in (amc_path.with_name(f"{subject}.asf"), amc_path.with_name(f"{subject}.asf.gz")):
        if cand.exists():
            return cand
    asfs = sorted(amc_path.parent.glob("*.asf*"))
    if len(asfs) != 1:
        raise FormatError(f"no skeleton: expected {subject}.asf (or a single .asf) beside the AMC", str(amc_path))
    return asfs[0]


def load_clip(path: str | Path, cfg: RetargetConfig = RetargetConfig(), asf: Path | None = None) -> RetargetedClip:
    """Read a BVH / ASF+AMC clip (plain or .gz) and retarget it to the canonical joints."""
    path = Path(path)
    name = path.name.lower().removesuffix(".gz")
    if name.endswith(".bvh"):
        m = bvh.load_bvh(path)
        smap = detect_skeleton(m.names, str(path))
        world = bvh.forward_kinematics(m, scale=smap.unit_m, translation=smap.translation)
        return _finish(str(path), smap, world, m.names, m.fps, cfg)
    if name.endswith(".amc"):
        skel = asfamc.load_asf(asf if asf is not None else find_asf(path))
        smap = detect_skeleton(skel.names, str(path))
        world = asfamc.forward_kinematics(skel, asfamc.load_amc(path, skel), scale=smap.unit_m)
        return _finish(str(path), smap, world, skel.names, CMU_AMC_FPS, cfg)
    raise FormatError("unknown mocap format: expected .bvh, .bvh.gz, .amc or .amc.gz", str(path))

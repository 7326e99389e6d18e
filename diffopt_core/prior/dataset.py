"""Training data for the prior: the 20 fps canonical-joint archive, a by-clip split, features and windows.

The archive (built by the mocap pipeline, e.g. `runs/mocap20.npz`) holds `joints` (N, 22, 3) float32 canonical
joints (+Y up, metres, 20 fps, all clips concatenated), `clip_offsets` (C+1,), `clip_names`, `clip_groups`
('bandai' | 'cmu'), `clip_licences` and `fps`.

Validation split: a clip is held out when the first 8 hex digits of sha1(split_key(clip name)), as an integer,
mod 1000 are below 1000 * val_fraction. It depends only on the name, so it is the same on every machine and does
not shift when clips are added. The key is the name itself except for the CMU salsa files, where NN and NN+15 are
the two partners of one take (shared/data/mocap/cmu/PROVENANCE.md) and share a key, so a take is never split.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.prior.features import FEATURE_DIM, PRIOR_FPS, joints_to_features, mirror_joints

REQUIRED_KEYS = ("joints", "clip_offsets", "clip_names", "clip_groups", "fps")


@dataclass
class Clip:
    """One mocap clip at 20 fps."""

    name: str
    group: str
    licence: str
    joints: np.ndarray  # (T, 22, 3)


_SALSA = re.compile(r"^(cmu/acrnn_dance/salsa/)(\d+)(\.bvh.*)$")


def split_key(name: str) -> str:
    """The name that decides a clip's split (partners of one salsa take share one)."""
    m = _SALSA.match(name)
    if m is None:
        return name
    n = (int(m.group(2)) - 1) % 15 + 1
    return f"{m.group(1)}{n:02d}{m.group(3)}"


def is_held_out(name: str, val_fraction: float) -> bool:
    """The deterministic by-clip validation rule described in the module docstring."""
    h = int(hashlib.sha1(split_key(name).encode("utf-8")).hexdigest()[:8], 16)
    return h % 1000 < round(1000 * val_fraction)


def load_clips(path: str | Path, groups: tuple[str, ...] | None = None) -> list[Clip]:
    """Read the archive's clips, keeping only `groups` (all when None)."""
    path = Path(path)
    if not path.is_file():
        raise FormatError("mocap archive not found", str(path))
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in REQUIRED_KEYS if k not in z.files]
        if missing:
            raise FormatError(f"mocap archive lacks keys {missing}", str(path))
        fps = float(z["fps"])
        if abs(fps - PRIOR_FPS) > 1e-6:
            raise FormatError(f"mocap archive is at {fps} fps; the prior needs {PRIOR_FPS}", str(path))
        joints, offsets = z["joints"], z["clip_offsets"]
        names, grps = [str(n) for n in z["clip_names"]], [str(g) for g in z["clip_groups"]]
        lic = [str(x) for x in z["clip_licences"]] if "clip_licences" in z.files else [""] * len(names)
    if joints.ndim != 3 or joints.shape[1:] != (22, 3) or len(offsets) != len(names) + 1:
        raise FormatError(f"bad shapes: joints {joints.shape}, {len(offsets)} offsets, {len(names)} names",
                          str(path))
    clips = [Clip(n, g, li, joints[offsets[i]:offsets[i + 1]].astype(np.float32))
             for i, (n, g, li) in enumerate(zip(names, grps, lic))]
    if groups is not None:
        unknown = set(groups) - set(grps)
        if unknown:
            raise ConfigError(f"unknown groups {sorted(unknown)}; the archive has {sorted(set(grps))}")
        clips = [c for c in clips if c.group in groups]
    return clips


def split_clips(clips: list[Clip], val_fraction: float) -> tuple[list[Clip], list[Clip]]:
    """(train, held_out) by clip name."""
    if not 0.0 < val_fraction < 0.5:
        raise ConfigError(f"val_fraction must be in (0, 0.5), got {val_fraction}")
    held = [c for c in clips if is_held_out(c.name, val_fraction)]
    train = [c for c in clips if not is_held_out(c.name, val_fraction)]
    if not train or not held:
        raise ConfigError(f"split left {len(train)} training and {len(held)} held-out clips; need both")
    return train, held


def clip_features(clips: list[Clip], mirror: bool, min_frames: int = 8) -> list[np.ndarray]:
    """Per-clip (T-1, 137) features, plus the mirrored copy of each clip when `mirror`."""
    out = []
    with torch.no_grad():
        for c in clips:
            if len(c.joints) < min_frames:
                continue
            j = torch.from_numpy(c.joints)
            out.append(joints_to_features(j).numpy())
            if mirror:
                out.append(joints_to_features(mirror_joints(j)).numpy())
    return out


class WindowSampler:
    """Random windows over a list of feature arrays, from a numpy Generator: `sample` for fixed-length windows
    (validation), `sample_groups` for training, which reaches every frame of every clip alike."""

    def __init__(self, feats: list[np.ndarray], mean: np.ndarray, std: np.ndarray) -> None:
        self.data = np.concatenate(feats).astype(np.float32)
        self.data = (self.data - mean) / std
        self.lengths = np.array([len(f) for f in feats])
        self.starts = np.concatenate(([0], np.cumsum(self.lengths)[:-1]))

    def sample(self, rng: np.random.Generator, batch: int, length: int) -> torch.Tensor:
        """(batch, length, 137) normalised windows lying inside single clips."""
        counts = np.maximum(self.lengths - length + 1, 0)
        total = counts.sum()
        if total == 0:
            raise ConfigError(f"no clip has {length} frames")
        k = rng.integers(0, total, size=batch)
        cum = np.cumsum(counts)
        ci = np.searchsorted(cum, k, side="right")
        within = k - (cum[ci] - counts[ci])
        idx = (self.starts[ci] + within)[:, None] + np.arange(length)[None]
        return torch.from_numpy(self.data[idx])

    def sample_groups(self, rng: np.random.Generator, batch: int, length: int) -> list[torch.Tensor]:
        """`batch` windows as one or two groups of equal-length (n, L, 137) windows (`anchored_windows`)."""
        return [torch.from_numpy(self.data[idx]) for idx in anchored_windows(self.lengths, rng, batch, length)]


def anchored_windows(lengths: np.ndarray, rng: np.random.Generator, batch: int, length: int) -> list[np.ndarray]:
    """Frame indices into the concatenation of segments of `lengths`: `batch` windows, each inside one segment, as
    one or two (n, L) groups of equal-length windows.

    Every frame is equally likely to anchor a window, whatever its segment's length. Windows in segments of at
    least `length` frames are `length` long; the rest form a second group as long as its shortest segment. Drawing
    only whole `length`-frame windows (`WindowSampler.sample`) never trains on a segment shorter than the window
    and under-weights the first and last frames of every segment: the mocap's runs and dashes are 2-4 s clips.
    """
    ends = np.cumsum(lengths)
    starts = ends - lengths
    anchor = rng.integers(0, ends[-1], size=batch)
    seg = np.searchsorted(ends, anchor, side="right")
    long = lengths[seg] >= length
    groups = []
    for pick in (long, ~long):
        if not pick.any():
            continue
        span = length if pick is long else int(lengths[seg[pick]].min())
        s, n = starts[seg[pick]], lengths[seg[pick]]
        lo = np.clip(anchor[pick] - rng.integers(0, span, size=int(pick.sum())), s, s + n - span)
        groups.append(lo[:, None] + np.arange(span)[None])
    return groups


def feature_stats(feats: list[np.ndarray], min_std: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std (floored at `min_std`) over all frames."""
    allf = np.concatenate(feats).astype(np.float64)
    mean, std = allf.mean(0), allf.std(0)
    assert mean.shape == (FEATURE_DIM,)
    return mean.astype(np.float32), np.maximum(std, min_std).astype(np.float32)

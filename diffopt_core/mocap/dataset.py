"""Build the prior's training archive: every mocap clip, retargeted to the canonical joints, at 20 fps, in one npz.

Keys (all clips concatenated along the first axis of `joints`):
  joints (N, 22, 3) float32 metres, +Y up, floor y = 0, source yaw; clip_offsets (C+1,) int64;
  clip_names (C,) str, path relative to the root; clip_groups (C,) 'bandai' | 'cmu'; clip_licences (C,) str;
  clip_skeletons (C,) str (joint_maps id); fps () float64; proportions () str ('source' keeps each rig's bone
  lengths, 'canonical' gives every clip the canonical body's, see proportions.py).
Clips shorter than `min_seconds` at the output rate, and files that fail to parse, are skipped and reported.
CMU duplicates are dropped with `cmu_trials.csv` (same subject and trial): the original ASF/AMC is kept over the
fixtures' copy and over the iClone conversion (docs/mocap.md).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from diffopt_core.errors import ConfigError, DiffoptError
from diffopt_core.io.atomic import write_atomic
from diffopt_core.mocap.proportions import to_target_proportions
from diffopt_core.mocap.resample import resample_linear
from diffopt_core.mocap.retarget import RetargetConfig, floor_height, load_clip

LICENCES = {
    "bandai": "CC BY-NC 4.0 (Bandai Namco Research Inc., non-commercial use only)",
    "cmu": "CMU Graphics Lab Motion Capture Database terms: free for all uses, may not be resold "
           "(mocap.cs.cmu.edu; created with funding from NSF EIA-0196217)",
}
"""Licence recorded per clip, by licence group."""
_CSV_PRIORITY = ("asfamc", "fixtures", "iclone_bvh")
_SUFFIXES = (".bvh", ".bvh.gz", ".amc", ".amc.gz")


@dataclass(frozen=True)
class DatasetSummary:
    """What `build_dataset` wrote and what it left out."""

    out: str
    """Path of the npz written."""
    clips: int
    """Clips written."""
    frames: int
    """Frames written (at `fps`)."""
    fps: float
    """Frame rate of the archive."""
    per_group: dict[str, tuple[int, int]] = field(default_factory=dict)
    """licence group -> (clips, frames)."""
    skipped_short: tuple[str, ...] = ()
    """Clips shorter than the minimum duration."""
    broken: tuple[tuple[str, str], ...] = ()
    """(clip, error message) for files that failed to parse or retarget."""
    duplicates: tuple[tuple[str, str], ...] = ()
    """(dropped clip, kept clip) pairs of the same CMU take."""

    @property
    def hours(self) -> float:
        return self.frames / self.fps / 3600.0

    def line(self) -> str:
        groups = ", ".join(f"{g}: {c} clips / {f / self.fps / 3600:.2f} h"
                           for g, (c, f) in sorted(self.per_group.items()))
        return (f"{self.out}: {self.clips} clips, {self.frames} frames at {self.fps:g} fps ({self.hours:.2f} h; "
                f"{groups}); skipped {len(self.skipped_short)} short, {len(self.broken)} broken, "
                f"{len(self.duplicates)} duplicates")


def list_clips(root: Path, groups: Iterable[str]) -> list[Path]:
    """Mocap files under root/<group>/ for each group, sorted."""
    files: list[Path] = []
    for g in groups:
        if g not in LICENCES:
            raise ConfigError(f"unknown group {g!r}; choose from {sorted(LICENCES)}")
        base = root / g
        if not base.is_dir():
            raise ConfigError(f"no folder {base} for group {g!r}")
        files += [p for p in base.rglob("*") if p.is_file() and p.name.lower().endswith(_SUFFIXES)]
    return sorted(files)


def find_duplicates(root: Path, files: list[Path]) -> dict[Path, Path]:
    """dropped -> kept, for files that `root/cmu/cmu_trials.csv` lists as the same CMU subject and trial."""
    table = root / "cmu" / "cmu_trials.csv"
    if not table.exists():
        return {}
    present = {p.resolve(): p for p in files}
    takes: dict[tuple[int, int], list[tuple[int, str, Path]]] = {}
    with table.open(newline="") as fh:
        for row in csv.DictReader(fh):
            subject, trial = row.get("cmu_subject", ""), row.get("cmu_trial", "")
            if not (subject.isdigit() and trial.isdigit()):
                continue
            cand = (root / "cmu" / row["file"]).resolve()
            real = next((present[c] for c in (cand, Path(str(cand) + ".gz")) if c in present), None)
            if real is None:
                continue
            group = row.get("group", "")
            rank = _CSV_PRIORITY.index(group) if group in _CSV_PRIORITY else len(_CSV_PRIORITY)
            takes.setdefault((int(subject), int(trial)), []).append((rank, str(real), real))
    dropped: dict[Path, Path] = {}
    for entries in takes.values():
        entries.sort()
        for _, _, p in entries[1:]:
            dropped[p] = entries[0][2]
    return dropped


def _process(args: tuple) -> tuple[str, np.ndarray | None, str, str]:
    path, expected_group, fps, cfg, rest = args
    try:
        clip = load_clip(path, cfg)
        if clip.licence_group != expected_group:
            raise DiffoptError(f"skeleton {clip.skeleton!r} belongs to {clip.licence_group!r}, "
                               f"found under {expected_group!r}")
        joints = clip.joints
        if rest is not None:
            joints = to_target_proportions(joints, rest)
            joints[..., 1] -= floor_height(joints, cfg.floor_quantile)
        joints = resample_linear(joints, clip.fps, fps).astype(np.float32)
        return path, joints, clip.skeleton, ""
    except DiffoptError as exc:
        return path, None, "", str(exc)


def build_dataset(root: Path, out: Path, groups: tuple[str, ...] = ("bandai", "cmu"), fps: float = 20.0,
                  min_seconds: float = 2.0, workers: int = 1, cfg: RetargetConfig = RetargetConfig(),
                  progress: Callable[[Iterable], Iterable] | None = None,
                  proportions: str = "source") -> DatasetSummary:
    """Read every clip under root/<group>/, retarget, resample to `fps`, write one npz to `out`."""
    root, out = Path(root), Path(out)
    if not 1 <= workers <= 2:
        raise ConfigError(f"workers must be 1 or 2 (the machine has 2 shared cores), got {workers}")
    if proportions not in ("source", "canonical"):
        raise ConfigError(f"proportions must be 'source' or 'canonical', got {proportions!r}")
    rest = None
    if proportions == "canonical":
        from diffopt_core.body.model import load_body

        rest = load_body().rest_joints(None).detach().cpu().numpy().astype(np.float64)
    files = list_clips(root, groups)
    dup = find_duplicates(root, files)
    todo = [p for p in files if p not in dup]
    jobs = [(str(p), p.relative_to(root).parts[0], fps, cfg, rest) for p in todo]
    if workers == 1:
        results: Iterable = map(_process, jobs)
    else:
        pool = get_context("fork").Pool(workers)
        results = pool.imap(_process, jobs, chunksize=8)
    if progress is not None:
        results = progress(results)
    kept, names, skels, grps, short, broken = [], [], [], [], [], []
    try:
        for path, joints, skel, err in results:
            rel = Path(path).relative_to(root).as_posix()
            if joints is None:
                broken.append((rel, err))
            elif len(joints) < round(min_seconds * fps):
                short.append(rel)
            else:
                kept.append(joints)
                names.append(rel)
                skels.append(skel)
                grps.append(Path(rel).parts[0])
    finally:
        if workers > 1:
            pool.close()
            pool.join()
    if not kept:
        raise ConfigError(f"no usable clips under {root} for groups {list(groups)}")
    offsets = np.concatenate(([0], np.cumsum([len(k) for k in kept]))).astype(np.int64)
    out.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"joints": np.concatenate(kept).astype(np.float32), "clip_offsets": offsets,
              "clip_names": np.array(names), "clip_groups": np.array(grps),
              "clip_licences": np.array([LICENCES[g] for g in grps]), "clip_skeletons": np.array(skels),
              "fps": np.float64(fps), "proportions": np.array(proportions)}

    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:  # a file object: np.savez would add ".npz" to a name without it
            np.savez(fh, **arrays)

    write_atomic(out, write)
    per_group = {g: (grps.count(g), int(sum(len(k) for k, gg in zip(kept, grps) if gg == g))) for g in set(grps)}
    return DatasetSummary(out=str(out), clips=len(kept), frames=int(offsets[-1]), fps=fps, per_group=per_group,
                          skipped_short=tuple(short), broken=tuple(broken),
                          duplicates=tuple((p.relative_to(root).as_posix(), k.relative_to(root).as_posix())
                                           for p, k in sorted(dup.items())))

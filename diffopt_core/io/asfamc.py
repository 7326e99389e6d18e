"""Acclaim ASF (skeleton) / AMC (motion) reader, plain or gzip, with forward kinematics, in numpy.

Convention (Acclaim, as in CalciferZh/AMCParser; docs/mocap.md): from the ASF `axis ax ay az XYZ`,
C = Rz(az) @ Ry(ay) @ Rx(ax); from the AMC dofs, M = Rz(rz) @ Ry(ry) @ Rx(rx); then
R_bone = R_parent @ C @ M @ C^-1 and the bone's end is p = p_parent + length * R_bone @ direction. The root uses
the same formula with its own axis/orientation and `tx ty tz`. Angles are degrees. Lengths are in ASF units:
`:units length 0.45` means 1 unit = 1/0.45 inch, so metres = value * 0.0254 / 0.45. Axes are the file's (Y up
for CMU). AMC files carry no frame rate; CMU's is 120 fps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from diffopt_core.errors import FormatError
from diffopt_core.geometry.arrays import euler_deg_to_rotmat
from diffopt_core.io.bvh import read_text

_DOFS = ("rx", "ry", "rz")


@dataclass(frozen=True)
class AsfSkeleton:
    """An ASF skeleton: the root followed by every bone, parents before children."""

    path: str
    """Where the file was read from."""
    names: tuple[str, ...]
    """(J,) 'root' then bone names."""
    parents: np.ndarray
    """(J,) int parent index (-1 for the root)."""
    directions: np.ndarray
    """(J, 3) unit bone direction in the world rest pose (0 for the root)."""
    lengths: np.ndarray
    """(J,) bone length, ASF units (0 for the root)."""
    axes: np.ndarray
    """(J, 3, 3) the bone's local frame C from `axis` (the root's from `:root axis` and `orientation`)."""
    dofs: tuple[tuple[str, ...], ...]
    """(J,) AMC value order per bone (subset of tx ty tz rx ry rz; the root's from `:root order`)."""
    length_unit: float
    """`:units length` (0.45 for CMU): metres = value * 0.0254 / length_unit."""
    root_position: np.ndarray
    """(3,) `:root position`, ASF units."""

    @property
    def metres_per_unit(self) -> float:
        return 0.0254 / self.length_unit


@dataclass(frozen=True)
class AmcMotion:
    """AMC frames: per-bone dof values in ASF `dof` order."""

    path: str
    """Where the file was read from."""
    values: dict[str, np.ndarray]
    """bone name -> (T, len(dofs)) values (degrees; the root's translations in ASF units)."""
    num_frames: int
    """T."""


def _rot_xyz(angles_deg: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """(..., 3) angles about x, y, z; rotate about order[0] first, in fixed axes: `XYZ` -> Rz @ Ry @ Rx."""
    seq = order.upper()[::-1]
    angles_deg = np.asarray(angles_deg, dtype=np.float64)
    return euler_deg_to_rotmat(angles_deg[..., ["XYZ".index(a) for a in seq]], seq)


def _floats(words: list[str], n: int, path: str, no: int, what: str) -> list[float]:
    if len(words) != n:
        raise FormatError(f"{what} needs {n} numbers, found {len(words)}", path, no)
    try:
        return [float(w) for w in words]
    except ValueError:
        raise FormatError(f"non-numeric value in {what}: {' '.join(words)!r}", path, no) from None


def _parse_bone(lines: list[tuple[int, list[str]]], path: str) -> dict:
    bone: dict = {"dof": ()}
    for no, words in lines:
        key, rest = words[0], words[1:]
        if key == "name":
            bone["name"] = rest[0] if rest else ""
        elif key == "direction":
            bone["direction"] = _floats(rest, 3, path, no, "direction")
        elif key == "length":
            bone["length"] = _floats(rest, 1, path, no, "length")[0]
        elif key == "axis":
            if len(rest) != 4 or sorted(rest[3].upper()) != ["X", "Y", "Z"]:
                raise FormatError("axis needs 'ax ay az XYZ'", path, no)
            bone["axis"] = (_floats(rest[:3], 3, path, no, "axis"), rest[3].upper())
        elif key == "dof":
            bad = [d for d in rest if d not in _DOFS + ("tx", "ty", "tz", "l")]
            if bad:
                raise FormatError(f"unknown dof {bad[0]!r}", path, no)
            bone["dof"] = tuple(rest)
        bone.setdefault("line", no)
    for key in ("name", "direction", "length", "axis"):
        if key not in bone:
            raise FormatError(f"bone block has no {key!r}", path, bone.get("line"))
    return bone


def parse_asf(text: str, path: str = "<asf>") -> AsfSkeleton:
    """Parse ASF text into an `AsfSkeleton`."""
    section, units, root, bones, hierarchy = "", {}, {}, [], []
    block: list[tuple[int, list[str]]] | None = None
    for no, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        if words[0].startswith(":"):
            section = words[0][1:]
            continue
        if section == "units" and len(words) >= 2:
            units[words[0]] = (words[1], no)
        elif section == "root":
            root[words[0]] = (words[1:], no)
        elif section == "bonedata":
            if words[0] == "begin":
                block = []
            elif words[0] == "end":
                if block is None:
                    raise FormatError("'end' without 'begin'", path, no)
                bones.append(_parse_bone(block, path))
                block = None
            elif block is not None:
                block.append((no, words))
        elif section == "hierarchy" and words[0] not in ("begin", "end"):
            hierarchy.append((no, words))
    if block is not None:
        raise FormatError("bone block not closed with 'end'", path, block[0][0] if block else None)
    if not bones or not hierarchy:
        raise FormatError("ASF needs :bonedata and :hierarchy sections", path)
    length_unit = 1.0
    if "length" in units:
        length_unit = _floats([units["length"][0]], 1, path, units["length"][1], "units length")[0]
    if "angle" in units and units["angle"][0].lower() not in ("deg", "degree", "degrees"):
        raise FormatError(f"only ':units angle deg' is supported, found {units['angle'][0]!r}", path,
                          units["angle"][1])
    return _assemble(path, root, bones, hierarchy, length_unit)


def _assemble(path: str, root: dict, bones: list[dict], hierarchy: list, length_unit: float) -> AsfSkeleton:
    by_name = {b["name"]: b for b in bones}
    parent_of: dict[str, str] = {}
    for no, words in hierarchy:
        for child in words[1:]:
            if child not in by_name:
                raise FormatError(f"hierarchy names unknown bone {child!r}", path, no)
            parent_of[child] = words[0]
    order = ["root"]
    frontier = ["root"]
    while frontier:
        name = frontier.pop(0)
        kids = [c for c, p in parent_of.items() if p == name]
        order.extend(kids)
        frontier.extend(kids)
    missing = [b["name"] for b in bones if b["name"] not in order]
    if missing:
        raise FormatError(f"bones not reachable from root in :hierarchy: {missing}", path)
    idx = {n: i for i, n in enumerate(order)}
    root_order, root_no = root.get("order", (["TX", "TY", "TZ", "RX", "RY", "RZ"], None))
    root_axis = root.get("axis", (["XYZ"], None))[0][0].upper()
    orient = root.get("orientation", (["0", "0", "0"], None))
    pos = root.get("position", (["0", "0", "0"], None))
    axes = [_rot_xyz(np.array(_floats(orient[0], 3, path, orient[1], "root orientation")), root_axis)]
    dirs, lens, dofs = [np.zeros(3)], [0.0], [tuple(w.lower() for w in root_order)]
    for name in order[1:]:
        b = by_name[name]
        axes.append(_rot_xyz(np.array(b["axis"][0]), b["axis"][1]))
        d = np.asarray(b["direction"])
        dirs.append(d / max(np.linalg.norm(d), 1e-12))
        lens.append(b["length"])
        dofs.append(tuple(b["dof"]))
    return AsfSkeleton(path=path, names=tuple(order), parents=np.array([-1] + [idx[parent_of[n]] for n in order[1:]]),
                       directions=np.array(dirs), lengths=np.array(lens), axes=np.array(axes),
                       dofs=tuple(dofs), length_unit=length_unit,
                       root_position=np.array(_floats(pos[0], 3, path, pos[1], "root position")))


def parse_amc(text: str, skeleton: AsfSkeleton, path: str = "<amc>") -> AmcMotion:
    """Parse AMC text against `skeleton`; every frame must list each bone with its dof count."""
    ndof = {n: len(d) for n, d in zip(skeleton.names, skeleton.dofs) if d}
    fast = _parse_amc_regular(text, ndof, path)
    return fast if fast is not None else _parse_amc_lines(text, ndof, path)


def _parse_amc_regular(text: str, ndof: dict[str, int], path: str) -> AmcMotion | None:
    """Vectorised path for the usual layout (every frame lists the same bones in the same order); None if not."""
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.strip().isdigit()), None)
    if start is None:
        return None
    tokens = " ".join(lines[start:]).split()
    names, k = [], 1
    while k < len(tokens) and not tokens[k].isdigit():
        name = tokens[k]
        if name not in ndof or name in names:
            return None
        names.append(name)
        k += 1 + ndof[name]
    per_frame = k
    if set(names) != set(ndof) or len(tokens) % per_frame:
        return None
    grid = np.array(tokens, dtype=object).reshape(-1, per_frame)
    n = grid.shape[0]
    if list(grid[:, 0]) != [str(i) for i in range(1, n + 1)]:
        return None
    values, col = {}, 1
    try:
        for name in names:
            if not (grid[:, col] == name).all():
                return None
            values[name] = grid[:, col + 1: col + 1 + ndof[name]].astype(np.float64)
            col += 1 + ndof[name]
    except ValueError:
        return None
    return AmcMotion(path=path, values=values, num_frames=n)


def _parse_amc_lines(text: str, ndof: dict[str, int], path: str) -> AmcMotion:
    """Line-by-line parse that names the first problem's line."""
    rows: dict[str, list[list[str]]] = {n: [] for n in ndof}
    frame, seen = 0, set()
    for no, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words or words[0][0] in "#:":
            continue
        if len(words) == 1 and words[0].isdigit():
            if frame and len(seen) != len(ndof):
                raise FormatError(f"frame {frame} lacks bones {sorted(set(ndof) - seen)}", path, no)
            frame, seen = frame + 1, set()
            continue
        name = words[0]
        if frame == 0:
            raise FormatError(f"bone line {name!r} before the first frame number", path, no)
        if name not in ndof:
            raise FormatError(f"unknown bone {name!r} (not in the ASF)", path, no)
        if len(words) - 1 != ndof[name]:
            raise FormatError(f"bone {name!r} needs {ndof[name]} values (ASF dof), found {len(words) - 1}", path, no)
        if name in seen:
            raise FormatError(f"bone {name!r} repeated in frame {frame}", path, no)
        seen.add(name)
        rows[name].append(words[1:])
    if frame == 0:
        raise FormatError("no frames", path)
    if len(seen) != len(ndof):
        raise FormatError(f"truncated: last frame {frame} lacks bones {sorted(set(ndof) - seen)}", path,
                          len(text.splitlines()) + 1)
    values = {}
    for name, r in rows.items():
        try:
            values[name] = np.array(r, dtype=np.float64).reshape(frame, ndof[name])
        except ValueError:
            _locate_bad(text, name, path)
    return AmcMotion(path=path, values=values, num_frames=frame)


def _locate_bad(text: str, name: str, path: str) -> None:
    for no, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if words and words[0] == name:
            for w in words[1:]:
                try:
                    float(w)
                except ValueError:
                    raise FormatError(f"non-numeric value {w!r} for bone {name!r}", path, no) from None
    raise FormatError(f"values of bone {name!r} could not be parsed", path)


def load_asf(path: str | Path) -> AsfSkeleton:
    """Read an `.asf` (or `.asf.gz`) file."""
    return parse_asf(read_text(path), str(path))


def load_amc(path: str | Path, skeleton: AsfSkeleton) -> AmcMotion:
    """Read an `.amc` or `.amc.gz` file for `skeleton`."""
    return parse_amc(read_text(path), skeleton, str(path))


def forward_kinematics(skeleton: AsfSkeleton, motion: AmcMotion, scale: float | None = None) -> np.ndarray:
    """(T, J, 3) world positions: the root, then each bone's end, in metres (scale=None: from `:units`)."""
    scale = skeleton.metres_per_unit if scale is None else scale
    T, J = motion.num_frames, len(skeleton.names)
    R = np.empty((T, J, 3, 3))
    p = np.empty((T, J, 3))
    for j, name in enumerate(skeleton.names):
        vals = motion.values.get(name, np.zeros((T, 0)))
        dofs = skeleton.dofs[j]
        angles = np.zeros((T, 3))
        trans = np.zeros((T, 3))
        for k, d in enumerate(dofs):
            if d in _DOFS:
                angles[:, _DOFS.index(d)] = vals[:, k]
            elif d in ("tx", "ty", "tz"):
                trans[:, "xyz".index(d[1])] = vals[:, k]
        C = skeleton.axes[j]
        local = C @ _rot_xyz(angles) @ C.T
        par = skeleton.parents[j]
        if par < 0:
            R[:, j] = local
            p[:, j] = skeleton.root_position + trans
        else:
            R[:, j] = R[:, par] @ local
            p[:, j] = p[:, par] + skeleton.lengths[j] * (R[:, j] @ skeleton.directions[j])
    return p * scale

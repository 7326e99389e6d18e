"""BVH reader (plain or gzip) and forward kinematics, in numpy.

Conventions (see docs/mocap.md): angles in the file are degrees; a joint's local rotation is the product of its
axis rotations in the listed CHANNELS order (`Zrotation Xrotation Yrotation` gives R = Rz @ Rx @ Ry); FK is
`R_world = R_world(parent) @ R` and `p_world = p_world(parent) + R_world(parent) @ t`, where t is the OFFSET, or
the joint's position channels (`translation="replace"`) or OFFSET + channels (`translation="add"`). The file has
no unit: `forward_kinematics(..., scale=)` converts file units to metres (0.01 for cm). The axes are the file's
(every BVH here is +Y up). End Sites become channel-less joints named `<parent>_End`.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from diffopt_core.errors import FormatError
from diffopt_core.geometry.arrays import euler_deg_to_rotmat

_ROT = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}


@dataclass(frozen=True)
class BvhMotion:
    """A parsed BVH file: skeleton (with End Sites as joints) and per-frame local transforms."""

    path: str
    """Where the file was read from."""
    names: tuple[str, ...]
    """(J,) joint names in file (depth-first) order; End Sites are `<parent>_End`."""
    parents: np.ndarray
    """(J,) int parent index, -1 for a ROOT; parents precede children."""
    offsets: np.ndarray
    """(J, 3) OFFSET of each joint in its parent's frame, file units."""
    channels: tuple[tuple[str, ...], ...]
    """(J,) CHANNELS names per joint, empty for End Sites."""
    is_end_site: np.ndarray
    """(J,) bool, True for End Sites."""
    local_rotations: np.ndarray
    """(T, J, 3, 3) float64 local rotation of each joint (identity where it has no rotation channel)."""
    channel_positions: np.ndarray
    """(T, J, 3) position-channel values (x, y, z), file units; 0 where a joint has none."""
    has_position: np.ndarray
    """(J,) bool, True for joints with position channels."""
    frame_time: float
    """Seconds per frame, from `Frame Time:`."""

    @property
    def num_frames(self) -> int:
        return int(self.local_rotations.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def root_translation(self) -> np.ndarray:
        """(T, 3) position channels of the first joint that has any (the joint that carries global motion)."""
        idx = np.flatnonzero(self.has_position)
        if idx.size == 0:
            return np.zeros((self.num_frames, 3))
        return self.channel_positions[:, idx[0]]

    def index(self, name: str) -> int:
        return self.names.index(name)


def read_text(path: str | Path) -> str:
    """File contents as text; gzip is detected from the magic bytes, so `.gz` and plain both work."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FormatError(f"cannot read file: {exc.strerror}", str(path)) from exc
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise FormatError(f"corrupt gzip stream: {exc}", str(path)) from exc
    return raw.decode("utf-8", errors="replace")


class _Tokens:
    """Hierarchy tokens with their 1-based line numbers."""

    def __init__(self, lines: list[str], path: str) -> None:
        self.items: list[tuple[str, int]] = []
        self.path = path
        self.motion_line = None
        for no, line in enumerate(lines, start=1):
            words = line.split()
            if words and words[0] == "MOTION":
                self.motion_line = no
                break
            self.items.extend((w, no) for w in words)
        self.pos = 0
        self.last_line = len(lines)

    def peek(self) -> tuple[str, int]:
        if self.pos >= len(self.items):
            return "", self.motion_line or self.last_line
        return self.items[self.pos]

    def take(self, expected: str | None = None) -> tuple[str, int]:
        tok, no = self.peek()
        if tok == "":
            raise FormatError("unexpected end of HIERARCHY" + (f", expected {expected!r}" if expected else ""),
                              self.path, no)
        if expected is not None and tok != expected:
            raise FormatError(f"expected {expected!r}, found {tok!r}", self.path, no)
        self.pos += 1
        return tok, no

    def number(self) -> float:
        tok, no = self.take()
        try:
            return float(tok)
        except ValueError:
            raise FormatError(f"expected a number, found {tok!r}", self.path, no) from None


def _parse_joint(tk: _Tokens, name: str, parent: int, out: dict) -> None:
    tk.take("{")
    idx = len(out["names"])
    out["names"].append(name)
    out["parents"].append(parent)
    out["end"].append(False)
    tk.take("OFFSET")
    out["offsets"].append([tk.number() for _ in range(3)])
    chans: list[str] = []
    if tk.peek()[0] == "CHANNELS":
        _, no = tk.take("CHANNELS")
        tok, no = tk.take()
        if not tok.isdigit():
            raise FormatError(f"CHANNELS count must be an integer, found {tok!r}", tk.path, no)
        for _ in range(int(tok)):
            ch, cno = tk.take()
            if ch not in _ROT and ch not in _POS:
                raise FormatError(f"unknown channel {ch!r} for joint {name!r} (CHANNELS says {tok})", tk.path, cno)
            chans.append(ch)
    out["channels"].append(tuple(chans))
    while True:
        tok, no = tk.take()
        if tok == "}":
            return
        if tok == "JOINT":
            child, _ = tk.take()
            _parse_joint(tk, child, idx, out)
        elif tok == "End":
            tk.take("Site")
            tk.take("{")
            tk.take("OFFSET")
            out["names"].append(f"{name}_End")
            out["parents"].append(idx)
            out["end"].append(True)
            out["offsets"].append([tk.number() for _ in range(3)])
            out["channels"].append(())
            tk.take("}")
        else:
            raise FormatError(f"expected JOINT, End Site or '}}' in joint {name!r}, found {tok!r}", tk.path, no)


def _parse_values(lines: list[str], first: int, n_frames: int, n_values: int, path: str) -> np.ndarray:
    """Frame lines `lines[first:]` -> (n_frames, n_values); any problem is reported with its line number."""
    body = [(first + i + 1, ln) for i, ln in enumerate(lines[first:]) if ln.strip()]
    if len(body) < n_frames:
        end = body[-1][0] + 1 if body else first + 1
        raise FormatError(f"truncated motion: header says {n_frames} frames, found {len(body)}", path, end)
    if len(body) > n_frames:
        raise FormatError(f"more frame lines than the header's {n_frames} frames", path, body[n_frames][0])
    if n_frames == 0:
        return np.zeros((0, n_values))
    try:
        data = np.loadtxt([ln for _, ln in body], dtype=np.float64, ndmin=2, comments=None)
        if data.shape == (n_frames, n_values) and np.isfinite(data).all():
            return data
    except ValueError:
        pass
    for no, ln in body:
        words = ln.split()
        if len(words) != n_values:
            raise FormatError(f"expected {n_values} values (sum of CHANNELS), found {len(words)}", path, no)
        for w in words:
            try:
                v = float(w)
            except ValueError:
                raise FormatError(f"non-numeric value {w!r}", path, no) from None
            if not np.isfinite(v):
                raise FormatError(f"non-finite value {w!r}", path, no)
    raise FormatError("motion values could not be parsed", path, first + 1)


def _header_number(line: str, key: str, no: int, path: str, kind: type) -> float | int:
    words = line.replace(":", ": ").split()
    if len(words) < 2 or " ".join(words[:-1]).replace(" :", ":") != key:
        raise FormatError(f"expected '{key} <value>', found {line.strip()!r}", path, no)
    try:
        value = kind(words[-1])
    except ValueError:
        raise FormatError(f"'{key}' needs a {kind.__name__}, found {words[-1]!r}", path, no) from None
    return value


def parse_bvh(text: str, path: str = "<bvh>") -> BvhMotion:
    """Parse BVH text (any channel order, per-joint channel counts, CRLF or LF)."""
    lines = text.splitlines()
    tk = _Tokens(lines, path)
    tk.take("HIERARCHY")
    out: dict = {"names": [], "parents": [], "offsets": [], "channels": [], "end": []}
    while tk.peek()[0] == "ROOT":
        tk.take("ROOT")
        name, _ = tk.take()
        _parse_joint(tk, name, -1, out)
    tok, no = tk.peek()
    if tok != "" or tk.motion_line is None:
        raise FormatError("expected ROOT or MOTION" + (f", found {tok!r}" if tok else " (file ends)"), path, no)
    if not out["names"]:
        raise FormatError("HIERARCHY has no ROOT", path, tk.motion_line)
    m = tk.motion_line  # 1-based line of MOTION; lines[m] is the next line
    if len(lines) < m + 2:
        raise FormatError("missing 'Frames:' / 'Frame Time:' after MOTION", path, len(lines) + 1)
    n_frames = int(_header_number(lines[m], "Frames:", m + 1, path, int))
    frame_time = float(_header_number(lines[m + 1], "Frame Time:", m + 2, path, float))
    if n_frames < 0 or not frame_time > 0:
        raise FormatError(f"need Frames >= 0 and Frame Time > 0, got {n_frames} and {frame_time}", path, m + 1)
    channels = tuple(out["channels"])
    n_values = sum(len(c) for c in channels)
    data = _parse_values(lines, m + 2, n_frames, n_values, path)
    return _build(path, out, channels, data, frame_time)


def _build(path: str, out: dict, channels: tuple[tuple[str, ...], ...], data: np.ndarray,
           frame_time: float) -> BvhMotion:
    J, T = len(channels), data.shape[0]
    rot = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    pos = np.zeros((T, J, 3))
    has_pos = np.zeros(J, dtype=bool)
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    col = 0
    for j, chans in enumerate(channels):
        order, cols = "", []
        for ch in chans:
            if ch in _POS:
                pos[:, j, _POS[ch]] = data[:, col]
                has_pos[j] = True
            else:
                order += _ROT[ch]
                cols.append(col)
            col += 1
        if order:
            g = groups.setdefault(order, ([], []))
            g[0].append(j)
            g[1].append(cols)
    for order, (joints, cols) in groups.items():
        rot[:, joints] = euler_deg_to_rotmat(data[:, np.asarray(cols)], order)
    return BvhMotion(path=path, names=tuple(out["names"]), parents=np.asarray(out["parents"], dtype=np.int64),
                     offsets=np.asarray(out["offsets"], dtype=np.float64), channels=channels,
                     is_end_site=np.asarray(out["end"], dtype=bool), local_rotations=rot,
                     channel_positions=pos, has_position=has_pos, frame_time=frame_time)


def load_bvh(path: str | Path) -> BvhMotion:
    """Read a `.bvh` or `.bvh.gz` file; raises FormatError with the 1-based line number on malformed input."""
    return parse_bvh(read_text(path), str(path))


def forward_kinematics(motion: BvhMotion, scale: float = 0.01,
                       translation: Literal["replace", "add"] = "replace") -> np.ndarray:
    """World positions (T, J, 3) in file units x `scale` (metres for scale=0.01 on a cm file), file axes.

    `translation` says how a joint's position channels combine with its OFFSET: "replace" (Blender, Holden's
    BVH.py) or "add" (three.js, fairmotion).
    """
    if translation not in ("replace", "add"):
        raise ValueError(f"translation must be 'replace' or 'add', got {translation!r}")
    T, J = motion.num_frames, len(motion.names)
    local_t = np.broadcast_to(motion.offsets, (T, J, 3)).copy()
    hp = motion.has_position
    if translation == "replace":
        local_t[:, hp] = motion.channel_positions[:, hp]
    else:
        local_t[:, hp] += motion.channel_positions[:, hp]
    R_world = np.empty((T, J, 3, 3))
    p_world = np.empty((T, J, 3))
    for j, p in enumerate(motion.parents):
        if p < 0:
            R_world[:, j] = motion.local_rotations[:, j]
            p_world[:, j] = local_t[:, j]
        else:
            R_world[:, j] = R_world[:, p] @ motion.local_rotations[:, j]
            p_world[:, j] = p_world[:, p] + np.einsum("tij,tj->ti", R_world[:, p], local_t[:, j])
    return p_world * scale

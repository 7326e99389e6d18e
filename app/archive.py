"""Stream check of an uploaded `.npz` before NumPy opens it: bounded work, whatever the archive claims.

In order: the end-of-central-directory record (member count, directory size, no ZIP64), then every member's
header (the name is a docs/bundle.md key + ".npy", not encrypted, stored or deflate, declared size under its
cap), then each member is inflated in 1 MiB chunks, counted against its cap and checked for the NumPy magic and
its CRC. The .npy header in the first chunk is read too (never its data): no object dtype (a pickle, which is
never loaded), and a declared shape whose bytes fit the cap (NumPy allocates what the header says before it
reads: a 400 GB shape was a MemoryError, a 500) and match what the member holds. A zip bomb costs at most its
caps; a corrupt stream is named. The caps come from the frame limit: each (T, ...) array holds
`PER_FRAME_ITEMS[key]` numbers per frame, 8 bytes each at most.
"""

from __future__ import annotations

import io
import struct
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from app.problems import InvalidInput
from diffopt_core.io.bundle import PER_FRAME_ITEMS, SINGLE_KEYS

EOCD_MAGIC, ZIP64_LOCATOR_MAGIC = b"PK\x05\x06", b"PK\x06\x07"
EOCD_BYTES, MAX_COMMENT_BYTES = 22, 65535
NPY_MAGIC = b"\x93NUMPY"
ITEM_BYTES = 8  # float64 / int64, the widest dtype a bundle array needs
NPY_HEADER_BYTES = 4096
SINGLE_KEY_BYTES = 64 * 1024  # a scalar, `image_size`, `body_shape` (<= 64 numbers) or the free-text `source`
MAX_MEMBERS = len(PER_FRAME_ITEMS) + len(SINGLE_KEYS)
MAX_DIRECTORY_BYTES = MAX_MEMBERS * 256
METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
CHUNK_BYTES = 1 << 20


def member_cap(key: str, max_frames: int) -> int:
    """Largest inflated size accepted for the member holding `key`."""
    if key in PER_FRAME_ITEMS:
        return max_frames * PER_FRAME_ITEMS[key] * ITEM_BYTES + NPY_HEADER_BYTES
    return SINGLE_KEY_BYTES


def total_cap(max_frames: int) -> int:
    """Largest inflated size of a whole bundle: every array, with the larger of the two pose encodings."""
    per_frame = sum(PER_FRAME_ITEMS.values()) - PER_FRAME_ITEMS["smpl_pose_aa"]
    return max_frames * per_frame * ITEM_BYTES + MAX_MEMBERS * NPY_HEADER_BYTES + len(SINGLE_KEYS) * SINGLE_KEY_BYTES


def _bad(problem: str, reason: str = "invalid-bundle", **limit: int) -> InvalidInput:
    extra = {"limit": limit} if limit else {}
    return InvalidInput(f"invalid track bundle: {problem}", reason=reason, errors=[problem], **extra)


def _check_directory(fh: BinaryIO, size: int) -> None:
    tail_len = min(size, EOCD_BYTES + MAX_COMMENT_BYTES)
    fh.seek(size - tail_len)
    tail = fh.read(tail_len)
    at = tail.rfind(EOCD_MAGIC)
    if at < 0 or tail_len - at < EOCD_BYTES:
        raise _bad("no ZIP end-of-central-directory record: the .npz archive is truncated or not a ZIP file")
    if at >= 20 and tail[at - 20:at - 16] == ZIP64_LOCATOR_MAGIC:
        raise _bad("ZIP64 archives are not accepted (a bundle is far below 4 GiB)")
    entries, directory_bytes = struct.unpack_from("<HI", tail, at + 10)
    if entries > MAX_MEMBERS:
        raise _bad(f"the archive has {entries} members, at most {MAX_MEMBERS} (the keys of docs/bundle.md)",
                   "bundle-limits", max_members=MAX_MEMBERS)
    if directory_bytes > MAX_DIRECTORY_BYTES:
        raise _bad(f"the archive's central directory has {directory_bytes} bytes, at most {MAX_DIRECTORY_BYTES}",
                   "bundle-limits", max_directory_bytes=MAX_DIRECTORY_BYTES)


def _check_header(info: zipfile.ZipInfo, seen: set[str], max_frames: int) -> str:
    """The member's bundle key, after its name, flags, method and declared size are checked."""
    name = info.filename
    key = name[:-4] if name.endswith(".npy") else None
    if key not in PER_FRAME_ITEMS and key not in SINGLE_KEYS:
        raise _bad(f"member {name!r} is not a bundle array: accepted members are <key>.npy for the keys of "
                   f"docs/bundle.md ({', '.join((*PER_FRAME_ITEMS, *SINGLE_KEYS))})")
    if name in seen:
        raise _bad(f"member {name!r} appears twice in the archive")
    if info.flag_bits & 0x1:
        raise _bad(f"member {name!r} is encrypted; bundles must not be encrypted")
    if info.compress_type not in METHODS:
        raise _bad(f"member {name!r} uses ZIP compression method {info.compress_type}; accepted: "
                   + ", ".join(f"{m} ({n})" for m, n in METHODS.items()))
    cap = member_cap(key, max_frames)
    if info.file_size > cap:
        raise _bad(f"member {name!r} inflates to {info.file_size} bytes, the limit is {cap} bytes "
                   f"({max_frames} frames)", "bundle-limits", max_member_bytes=cap, max_frames=max_frames)
    return key


def _npy_layout(name: str, head: bytes, cap: int, max_frames: int) -> int:
    """The member's full size as its .npy header (in `head`, the first chunk) states it: header + data bytes.
    Refuses an object dtype (its data is a pickle) and a shape whose data would not fit the cap."""
    if not head.startswith(NPY_MAGIC):
        raise _bad(f"member {name!r} is not a .npy array (no NumPy magic)")
    fh = io.BytesIO(head)
    try:
        version = np.lib.format.read_magic(fh)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
            np.lib.format.read_array_header_2_0
        shape, _, dtype = read_header(fh, max_header_size=NPY_HEADER_BYTES)
    except (ValueError, TypeError, SyntaxError, EOFError) as exc:
        raise _bad(f"member {name!r} has an unreadable .npy header ({exc})") from None
    if dtype.hasobject:
        raise _bad(f"member {name!r} holds an object array (dtype {dtype}): its data would be a pickle, which "
                   "is never loaded; bundle arrays are numbers or a string")
    data = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if fh.tell() + data > cap:
        raise _bad(f"member {name!r} declares shape {tuple(shape)} of {dtype} ({data} bytes), the limit is {cap} "
                   f"bytes ({max_frames} frames)", "bundle-limits", max_member_bytes=cap, max_frames=max_frames)
    return fh.tell() + data


def _inflate(zf: zipfile.ZipFile, info: zipfile.ZipInfo, cap: int, max_frames: int) -> int:
    """Inflate one member in chunks (never whole); returns its size. zipfile checks the CRC at the end."""
    done, expected = 0, 0
    try:
        with zf.open(info) as fh:
            while chunk := fh.read(CHUNK_BYTES):
                if done == 0:
                    expected = _npy_layout(info.filename, chunk, cap, max_frames)
                done += len(chunk)
                if done > cap:
                    raise _bad(f"member {info.filename!r} inflates past {cap} bytes", "bundle-limits",
                               max_member_bytes=cap)
    except zlib.error as exc:
        raise _bad(f"member {info.filename!r} has a corrupt deflate stream ({exc})") from None
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise _bad(f"member {info.filename!r} is corrupt ({exc.__class__.__name__}: {exc})") from None
    if done == 0:
        raise _bad(f"member {info.filename!r} is empty, not a .npy array")
    if done != expected:
        raise _bad(f"member {info.filename!r} holds {done} bytes, its .npy header states {expected}")
    return done


def check_npz(path: Path, max_frames: int) -> None:
    """Raise InvalidInput (422, naming the member and the limit) unless `path` is a plain, bounded .npz."""
    size = path.stat().st_size
    with path.open("rb") as raw:
        _check_directory(raw, size)
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise _bad(f"not a readable .npz archive ({exc.__class__.__name__}: {exc})") from None
    with zf:
        infos, caps = zf.infolist(), {}
        for info in infos:
            caps[info.filename] = member_cap(_check_header(info, set(caps), max_frames), max_frames)
        declared, limit = sum(i.file_size for i in infos), total_cap(max_frames)
        if declared > limit:
            raise _bad(f"the archive inflates to {declared} bytes, the limit is {limit} bytes ({max_frames} frames)",
                       "bundle-limits", max_total_bytes=limit, max_frames=max_frames)
        for info in infos:
            _inflate(zf, info, caps[info.filename], max_frames)

"""Hand-built ZIP archives for the admission tests: every header field is ours to set (flags, compression
method, declared sizes, CRC), which `zipfile` will not write. Layout: APPNOTE.TXT 4.3 (local headers, central
directory, end record), no ZIP64."""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass

import numpy as np

DOS_DATE_1980 = 0x21


@dataclass
class Member:
    """One archive member: `payload` is written as is (already compressed for method 8)."""

    name: str
    payload: bytes
    size: int
    crc: int
    method: int = 0
    flags: int = 0


def npy_bytes(value: object) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(value), allow_pickle=False)
    return buf.getvalue()


def stored(name: str, raw: bytes, **kw: int) -> Member:
    return Member(name, raw, len(raw), zlib.crc32(raw), **kw)


def deflated(name: str, raw: bytes, **kw: int) -> Member:
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    return Member(name, c.compress(raw) + c.flush(), len(raw), zlib.crc32(raw), method=8, **kw)


def zeros_bomb(name: str, inflated: int, declared: int | None = None) -> Member:
    """A deflate stream of an .npy header then `inflated` zero bytes, built fast: a 64 MiB block of zeros is
    compressed once and repeated (a full flush resets the window, so every repeat is the same bytes)."""
    header = npy_bytes(np.zeros(0))[:128]
    block = 64 << 20
    assert inflated % block == 0
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = c.compress(header) + c.flush(zlib.Z_FULL_FLUSH)
    rep = zlib.compressobj(9, zlib.DEFLATED, -15)
    zeros = bytes(block)
    again = rep.compress(zeros) + rep.flush(zlib.Z_FULL_FLUSH)
    payload = first + again * (inflated // block) + zlib.compressobj(9, zlib.DEFLATED, -15).flush()
    crc = zlib.crc32(header)
    for _ in range(inflated // block):
        crc = zlib.crc32(zeros, crc)
    size = len(header) + inflated
    return Member(name, payload, size if declared is None else declared, crc, method=8)


def zip_bytes(members: list[Member]) -> bytes:
    out, central = io.BytesIO(), io.BytesIO()
    for m in members:
        offset, name = out.tell(), m.name.encode()
        out.write(struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, m.flags, m.method, 0, DOS_DATE_1980, m.crc,
                              len(m.payload), m.size, len(name), 0) + name + m.payload)
        central.write(struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 20, 20, m.flags, m.method, 0,
                                  DOS_DATE_1980, m.crc, len(m.payload), m.size, len(name), 0, 0, 0, 0, 0, offset)
                      + name)
    cd = central.getvalue()
    end = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(members), len(members), len(cd), out.tell(), 0)
    return out.getvalue() + cd + end


def bundle_members(arrays: dict[str, np.ndarray]) -> list[Member]:
    return [stored(f"{k}.npy", npy_bytes(v)) for k, v in arrays.items()]

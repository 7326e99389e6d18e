"""Hand-built ZIP archives for the admission tests: every header field is ours to set (flags, compression
method, declared sizes, CRC), which `zipfile` will not write. Layout: APPNOTE.TXT 4.3 (local headers, central
directory, end record), and the ZIP64 forms an attacker would try (4.3.14-4.3.15 end record and locator, 4.5.3
extra field)."""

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
    extra: bytes = b""
    """The central directory entry's extra field (e.g. a ZIP64 one, `zip64_sizes`)."""
    header_sizes: tuple[int, int] | None = None
    """(compressed, uncompressed) as the central directory states them; default: the real ones."""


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


def zip64_sizes(m: Member, declared: int) -> Member:
    """`m` with its central directory sizes moved into a ZIP64 extra field that states `declared` bytes
    uncompressed (the 32-bit fields say 0xFFFFFFFF, "see the extra field")."""
    m.extra = struct.pack("<HHQQ", 0x0001, 16, declared, len(m.payload))
    m.header_sizes = (0xFFFFFFFF, 0xFFFFFFFF)
    return m


def zip_bytes(members: list[Member], zip64_end: bool = False) -> bytes:
    """The archive; `zip64_end` adds a ZIP64 end record and its locator before the classic end record."""
    out, central = io.BytesIO(), io.BytesIO()
    for m in members:
        offset, name = out.tell(), m.name.encode()
        out.write(struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, m.flags, m.method, 0, DOS_DATE_1980, m.crc,
                              len(m.payload), m.size, len(name), 0) + name + m.payload)
        packed, size = m.header_sizes or (len(m.payload), m.size)
        central.write(struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 45 if m.extra else 20, 20, m.flags,
                                  m.method, 0, DOS_DATE_1980, m.crc, packed, size, len(name), len(m.extra), 0, 0,
                                  0, 0, offset) + name + m.extra)
    cd, cd_at = central.getvalue(), out.tell()
    zip64 = b""
    if zip64_end:
        record = struct.pack("<4sQHHIIQQQQ", b"PK\x06\x06", 44, 45, 45, 0, 0, len(members), len(members),
                             len(cd), cd_at)
        zip64 = record + struct.pack("<4sIQI", b"PK\x06\x07", 0, cd_at + len(cd), 1)
    end = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(members), len(members), len(cd), cd_at, 0)
    return out.getvalue() + cd + zip64 + end


def cut_central_directory(archive: bytes, keep: float = 0.5) -> bytes:
    """`archive` with its central directory cut to `keep` of its length, the end record unchanged (it still
    states the full directory size and offset)."""
    end_at = archive.rfind(b"PK\x05\x06")
    cd_size, cd_at = struct.unpack_from("<II", archive, end_at + 12)
    return archive[:cd_at] + archive[cd_at:cd_at + int(cd_size * keep)] + archive[end_at:]


def npy_header_only(shape: tuple[int, ...], dtype: str = "<f8", data: bytes = bytes(64)) -> bytes:
    """An .npy whose header declares `shape` but which holds only `data`: NumPy sizes its buffer from the header
    before it reads a byte."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue() + data


def bundle_members(arrays: dict[str, np.ndarray]) -> list[Member]:
    return [stored(f"{k}.npy", npy_bytes(v)) for k, v in arrays.items()]

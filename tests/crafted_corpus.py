"""The crafted-input corpus of issue #13: every file an attacker would try against `POST /v1/jobs`, with the answer
it must get (a 4xx problem naming the field or the limit). Bundles are built with `crafted_inputs` (every ZIP
header field ours to set); videos from a real MP4 of the shared data and small MJPEG files, cut or with their
headers patched. `tests/test_service_crafted.py` posts each one and counts the corpus."""

from __future__ import annotations

import io
import pathlib
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from conftest import bundle_bytes
from diffopt_core.io.bundle import PER_FRAME_ITEMS
from app.archive import MAX_MEMBERS, member_cap
from crafted_inputs import (Member, bundle_members, cut_central_directory, deflated, npy_bytes, npy_header_only,
                            stored, zeros_bomb, zip64_sizes, zip_bytes)


@dataclass(frozen=True)
class Where:
    """What a case's file may be built from: a scratch folder and the shared data."""

    tmp: Path
    shared: Path

    @property
    def canary(self) -> Path:
        """Created if an object array's pickle is ever loaded (it must never be)."""
        return self.tmp / "unpickled"


@dataclass(frozen=True)
class Case:
    make: Callable[[Where], bytes]
    reason: str
    words: tuple[str, ...]
    """Each must appear in the problem's `detail`: the field or member, and the limit."""
    status: int = 422
    name: str = "crafted.npz"
    settings: dict[str, object] = field(default_factory=dict)
    """ApiSettings overrides (a lower limit, so the file stays small)."""


def good_arrays() -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(bundle_bytes())) as data:
        return {k: data[k] for k in data.files}


def with_member(member: Member) -> bytes:
    return zip_bytes([*bundle_members(good_arrays()), member])


def with_members_replaced(name: str, make: Callable[[bytes], Member]) -> bytes:
    members = bundle_members(good_arrays())
    raw = next(m for m in members if m.name == name).payload
    return zip_bytes([m if m.name != name else make(raw) for m in members])


def with_array(key: str, value: np.ndarray) -> bytes:
    """The good bundle with `key` replaced (or added), written as it is (np.savez may not write it)."""
    return zip_bytes(bundle_members({**good_arrays(), key: value}))


def with_npy(key: str, raw: bytes) -> bytes:
    """The good bundle with the member of `key` (replaced or added) holding `raw` as it is."""
    members = [m for m in bundle_members(good_arrays()) if m.name != f"{key}.npy"]
    return zip_bytes([*members, stored(f"{key}.npy", raw)])


def corrupt_deflate(raw: bytes) -> Member:
    m = deflated("keypoints.npy", raw)
    m.payload = m.payload[:40] + bytes(b ^ 0x5A for b in m.payload[40:80]) + m.payload[80:]
    return m


def kp_with(index: tuple, value: float) -> np.ndarray:
    kp = good_arrays()["keypoints"].copy()
    kp[index] = value
    return kp


class Canary:
    """Pickles to a call that creates `path`: loading its pickle would show as a file."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple:
        return pathlib.Path.touch, (pathlib.Path(self.path),)


def pickled_npy(where: Where) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.array([Canary(where.canary)] * 3, dtype=object), allow_pickle=True)
    return buf.getvalue()


def declared_only(key: str, size: int) -> Member:
    """A member whose headers state `size` inflated bytes (its payload is a small, valid .npy)."""
    m = stored(f"{key}.npy", npy_bytes(np.zeros(3)))
    m.size = size
    return m


def over_total_cap() -> bytes:
    """Every per-frame member declares exactly its own cap (each passes), together past the archive's."""
    return zip_bytes([declared_only(k, member_cap(k, 18_000)) for k in PER_FRAME_ITEMS])


def bundle(**replace: np.ndarray) -> Callable[[Where], bytes]:
    return lambda _: bundle_bytes(**replace)


def archive(make: Callable[[], bytes]) -> Callable[[Where], bytes]:
    return lambda _: make()


def nd(value: object, dtype: object = None) -> np.ndarray:
    return np.asarray(value, dtype=dtype)


G = good_arrays  # short, for the table
BUNDLE_CASES = {
    # scalar fields of the wrong shape or type
    "format_version_shape_2": Case(bundle(format_version=nd([1, 1])), "invalid-bundle",
                                   ("'format_version' has shape (2,)", "expected ()")),
    "height_m_string": Case(bundle(height_m=np.str_("tall")), "invalid-bundle",
                            ("'height_m' has dtype <U4", "a number in metres")),
    "init_rest_pose_shape_2": Case(bundle(init_rest_pose=nd(["a-pose", "body"])), "invalid-bundle",
                                   ("'init_rest_pose' has shape (2,)",)),
    # members that are not bundle arrays
    "raw_member": Case(archive(lambda: with_member(stored("fps", b"30"))), "invalid-bundle",
                       ("member 'fps' is not a bundle array", "<key>.npy")),
    "raw_bytes_in_npy_member": Case(archive(lambda: with_member(stored("source.npy", b"plain text, not NumPy"))),
                                    "invalid-bundle", ("'source.npy' is not a .npy array",)),
    "empty_member": Case(archive(lambda: with_npy("cam_R", b"")), "invalid-bundle", ("'cam_R.npy' is empty",)),
    "extra_key": Case(archive(lambda: with_member(stored("weights.npy", npy_bytes(np.zeros(3))))), "invalid-bundle",
                      ("'weights.npy' is not a bundle array", "cam_trust")),
    "duplicate_member": Case(archive(lambda: with_member(stored("keypoints.npy", npy_bytes(G()["keypoints"])))),
                             "invalid-bundle", ("'keypoints.npy' appears twice",)),
    "duplicate_through_nul_in_name": Case(
        archive(lambda: with_member(stored("cam_t.npy\x00.txt", npy_bytes(G()["cam_t"])))), "invalid-bundle",
        ("'cam_t.npy' appears twice",)),
    "too_many_members": Case(archive(lambda: zip_bytes([stored(f"k{i}.npy", npy_bytes(0)) for i in range(40)])),
                             "bundle-limits", ("40 members", f"at most {MAX_MEMBERS}")),
    # path traversal in member names (nothing is ever extracted; the names are refused anyway)
    "traversal_dotdot": Case(archive(lambda: with_member(stored("../x.npy", npy_bytes(0)))), "invalid-bundle",
                             ("member '../x.npy' is not a bundle array",)),
    "traversal_dotdot_key": Case(archive(lambda: with_members_replaced(
        "cam_R.npy", lambda r: stored("../../cam_R.npy", r))), "invalid-bundle",
        ("member '../../cam_R.npy' is not a bundle array",)),
    "traversal_absolute": Case(archive(lambda: with_member(stored("/etc/cron.d/x.npy", npy_bytes(0)))),
                               "invalid-bundle", ("member '/etc/cron.d/x.npy' is not a bundle array",)),
    "traversal_backslash": Case(archive(lambda: with_member(stored("..\\..\\fps.npy", npy_bytes(0)))),
                                "invalid-bundle", ("is not a bundle array", "fps.npy")),
    "traversal_subfolder": Case(archive(lambda: with_members_replaced(
        "keypoints.npy", lambda r: stored("bundle/keypoints.npy", r))), "invalid-bundle",
        ("member 'bundle/keypoints.npy' is not a bundle array",)),
    # ZIP header fields
    "encrypted_flag": Case(archive(lambda: with_members_replaced(
        "keypoints.npy", lambda r: stored("keypoints.npy", r, flags=1))), "invalid-bundle",
        ("'keypoints.npy' is encrypted",)),
    "compression_method_99": Case(archive(lambda: with_members_replaced(
        "cam_R.npy", lambda r: stored("cam_R.npy", r, method=99))), "invalid-bundle",
        ("'cam_R.npy' uses ZIP compression method 99", "8 (deflate)")),
    "compression_method_12_bzip2": Case(archive(lambda: with_members_replaced(
        "cam_t.npy", lambda r: stored("cam_t.npy", r, method=12))), "invalid-bundle",
        ("'cam_t.npy' uses ZIP compression method 12",)),
    "corrupt_deflate": Case(archive(lambda: with_members_replaced("keypoints.npy", corrupt_deflate)),
                            "invalid-bundle", ("'keypoints.npy'", "corrupt")),
    "bad_crc": Case(archive(lambda: with_members_replaced(
        "fps.npy", lambda r: Member("fps.npy", r, len(r), 0x12345678))), "invalid-bundle",
        ("'fps.npy' is corrupt", "CRC")),
    # zip bombs: the per-member and whole-archive caps from the frame limit
    "bomb_declared_2gib": Case(archive(lambda: zip_bytes([zeros_bomb("keypoints.npy", 2 << 30)])), "bundle-limits",
                               ("'keypoints.npy' inflates to 2147483776 bytes", "18000 frames")),
    "bomb_lying_size": Case(archive(lambda: zip_bytes([zeros_bomb("keypoints.npy", 256 << 20, declared=4096)])),
                            "invalid-bundle", ("'keypoints.npy' is corrupt", "CRC")),
    "bomb_total_past_cap": Case(archive(over_total_cap), "bundle-limits",
                                ("the archive inflates to", "18000 frames")),
    "bomb_single_key_member": Case(archive(lambda: with_member(declared_only("source", 1 << 20))), "bundle-limits",
                                   ("'source.npy' inflates to 1048576 bytes", "65536 bytes")),
    # ZIP64 and damaged directories
    "zip64_end_record": Case(archive(lambda: zip_bytes(bundle_members(G()), zip64_end=True)), "invalid-bundle",
                             ("ZIP64 archives are not accepted",)),
    "zip64_extra_lying_huge": Case(archive(lambda: with_members_replaced(
        "keypoints.npy", lambda r: zip64_sizes(stored("keypoints.npy", r), 1 << 40))), "bundle-limits",
        ("'keypoints.npy' inflates to 1099511627776 bytes",)),
    "zip64_extra_lying_small": Case(archive(lambda: with_members_replaced(
        "keypoints.npy", lambda r: zip64_sizes(stored("keypoints.npy", r), 200))), "invalid-bundle",
        ("'keypoints.npy' is corrupt",)),
    "truncated_archive": Case(archive(lambda: bundle_bytes()[:3000]), "invalid-bundle",
                              ("end-of-central-directory",)),
    "truncated_central_directory": Case(archive(lambda: cut_central_directory(bundle_bytes())), "invalid-bundle",
                                        ("not a readable .npz archive",)),
    "zip_magic_then_garbage": Case(archive(lambda: b"PK\x03\x04" + bytes(range(256)) * 8), "invalid-bundle",
                                   ("end-of-central-directory",)),
    "empty_zip": Case(archive(lambda: zip_bytes([])), "not-a-video", ("neither a track bundle",), status=415),
    # .npy payloads NumPy must not be trusted with
    "object_array_pickle": Case(lambda w: with_npy("keypoints", pickled_npy(w)), "invalid-bundle",
                                ("'keypoints.npy'", "object")),
    "object_array_pickle_in_source": Case(lambda w: with_npy("source", pickled_npy(w)), "invalid-bundle",
                                          ("'source.npy'", "object")),
    "npy_header_huge_shape": Case(archive(lambda: with_npy("keypoints", npy_header_only((10**9, 17, 3)))),
                                  "bundle-limits", ("'keypoints.npy'", "(1000000000, 17, 3)", "18000 frames")),
    "npy_header_longer_than_data": Case(archive(lambda: with_npy("cam_t", npy_header_only((12, 3))))
                                        , "invalid-bundle", ("'cam_t.npy'", "holds")),
    # values: NaN / Inf, wrong dtypes, fps, frame counts
    "keypoints_nan_xy": Case(bundle(keypoints=kp_with((3, 5, 0), np.nan)), "invalid-bundle",
                             ("'keypoints' has NaN/Inf coordinates",)),
    "keypoint_confidence_inf": Case(bundle(keypoints=kp_with((0, 0, 2), np.inf)), "invalid-bundle",
                                    ("keypoint confidences must be finite",)),
    "cam_t_inf": Case(bundle(cam_t=np.where(np.eye(12, 3) > 0, np.inf, G()["cam_t"])), "invalid-bundle",
                      ("'cam_t' contains NaN or Inf",)),
    "cam_intrinsics_nan": Case(bundle(cam_intrinsics=np.full((12, 4), np.nan)), "invalid-bundle",
                               ("'cam_intrinsics' contains NaN or Inf",)),
    "init_local_rotmats_nan": Case(bundle(init_local_rotmats=np.full((12, 22, 3, 3), np.nan)), "invalid-bundle",
                                   ("'init_local_rotmats' contains NaN or Inf",)),
    "keypoints_strings": Case(bundle(keypoints=np.full((12, 17, 3), "x")), "invalid-bundle",
                              ("'keypoints'", "<U1")),
    "keypoints_numeric_strings": Case(archive(lambda: with_array("keypoints", G()["keypoints"].astype("U32"))),
                                      "invalid-bundle", ("'keypoints'", "<U32")),
    "keypoints_complex": Case(bundle(keypoints=G()["keypoints"] + 1j), "invalid-bundle",
                              ("'keypoints'", "complex128")),
    "image_size_strings": Case(bundle(image_size=nd(["640", "480"])), "invalid-bundle", ("'image_size'", "<U3")),
    "fps_string": Case(archive(lambda: with_array("fps", np.str_("30"))), "invalid-bundle", ("'fps'", "<U2")),
    "fps_complex": Case(archive(lambda: with_array("fps", np.complex128(30 + 1j))), "invalid-bundle",
                        ("'fps'", "complex128")),
    "fps_zero": Case(bundle(fps=np.float64(0)), "invalid-bundle", ("'fps' is 0.0", "0 < fps <= 240")),
    "fps_negative": Case(bundle(fps=np.float64(-30)), "invalid-bundle", ("'fps' is -30.0", "0 < fps <= 240")),
    "fps_nan": Case(bundle(fps=np.float64(np.nan)), "invalid-bundle", ("'fps' is nan", "0 < fps <= 240")),
    "fps_over_limit": Case(bundle(fps=np.float64(1e6)), "invalid-bundle", ("'fps' is 1000000.0", "0 < fps <= 240")),
    "frame_counts_disagree": Case(bundle(cam_t=G()["cam_t"][:11]), "invalid-bundle",
                                  ("frame counts disagree", "cam_t has 11")),
    "one_frame": Case(lambda _: bundle_bytes(frames=1), "invalid-bundle", ("1 frame(s), at least 2",)),
    "frames_over_max_bundle_frames": Case(lambda _: bundle_bytes(frames=21), "bundle-limits",
                                          ("the bundle has 21 frames, the limit is 20",),
                                          settings={"max_bundle_frames": 20}),
    # not an archive at all, under a .npz name
    "text_named_npz": Case(archive(lambda: b"fps=30\nkeypoints=...\n"), "not-a-video", ("neither a track bundle",),
                           status=415),
    "plain_npy_named_npz": Case(archive(lambda: npy_bytes(G()["keypoints"])), "not-a-video",
                                ("neither a track bundle",), status=415),
    "empty_file": Case(archive(lambda: b""), "empty-file", ("empty (0 bytes)",)),
}


def mjpeg(path: Path, size: tuple[int, int], frames: int = 12, fps: float = 30) -> bytes:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for i in range(frames):
        w.write(np.full((size[1], size[0], 3), (10 * i) % 256, np.uint8))
    w.release()
    return path.read_bytes()


def small_avi(where: Where, **kw: object) -> bytes:
    return mjpeg(where.tmp / "v.avi", (64, 48), **kw)


def avi_declaring(where: Where, width: int, height: int) -> bytes:
    """A 64x48 MJPEG AVI whose headers (avih, strf, vprp) and every JPEG's SOF0 state `width` x `height`."""
    data = bytearray(small_avi(where))
    for tag, offset in ((b"avih", 32), (b"strf", 4), (b"vprp", 24)):
        at = data.find(tag)
        if at >= 0:
            struct.pack_into("<ii", data, at + 8 + offset, width, height)
    at = data.find(b"\xff\xc0")
    while at >= 0:
        struct.pack_into(">HH", data, at + 5, height, width)
        at = data.find(b"\xff\xc0", at + 2)
    return bytes(data)


def avi_at_rate(where: Where, rate: int, scale: int = 1) -> bytes:
    """A 64x48 MJPEG AVI whose stream header (strh) states `rate` / `scale` frames per second."""
    data = bytearray(small_avi(where))
    struct.pack_into("<I", data, data.find(b"avih") + 8, max(1, 10**6 * scale // rate))  # dwMicroSecPerFrame
    struct.pack_into("<II", data, data.find(b"strh") + 8 + 20, scale, rate)  # dwScale, dwRate
    return bytes(data)


def walker(where: Where) -> bytes:
    return (where.shared / "videos" / "walker_follow.mp4").read_bytes()


def mp4_boxes(mp4: bytes) -> dict[bytes, bytes]:
    """The top-level boxes of a (32-bit size) MP4 by type."""
    boxes, pos = {}, 0
    while pos + 8 <= len(mp4):
        size, kind = struct.unpack_from(">I4s", mp4, pos)
        boxes[kind] = mp4[pos:pos + size]
        pos += size
    return boxes


def moov_last(where: Where, keep: float) -> bytes:
    """walker_follow.mp4 as a non-faststart file (ftyp, mdat, then moov), its moov cut to `keep`."""
    b = mp4_boxes(walker(where))
    return b[b"ftyp"] + b[b"mdat"] + b[b"moov"][:int(len(b[b"moov"]) * keep)]


def image(ext: str) -> Callable[[Where], bytes]:
    return lambda _: cv2.imencode(ext, np.full((48, 64, 3), 128, np.uint8))[1].tobytes()


def mkv(where: Where) -> bytes:
    return mjpeg(where.tmp / "v.mkv", (64, 48), frames=30)


EBML_HEADER_ONLY = b"\x1a\x45\xdf\xa3\x84\x42\x86\x81\x01"

VIDEO_CASES = {
    # cut or padded containers, told from their headers
    "mp4_trailing_64bit_free_box": Case(lambda w: walker(w) + b"\x00\x00\x00\x01free", "truncated-video",
                                        ("box 'free'", "64-bit size"), name="crafted.mp4"),
    "mp4_cut_in_mdat": Case(lambda w: walker(w)[:700_000], "truncated-video", ("box 'mdat' at byte 3204",),
                            name="crafted.mp4"),
    "mp4_moov_at_end_cut": Case(lambda w: moov_last(w, 0.5), "truncated-video", ("box 'moov'", "remain"),
                                name="crafted.mp4"),
    "mp4_moov_at_end_missing": Case(lambda w: moov_last(w, 0.0), "corrupt-video", ("'moov' index is missing",),
                                    name="crafted.mp4"),
    "mp4_box_size_4": Case(lambda w: mp4_boxes(walker(w))[b"ftyp"] + b"\x00\x00\x00\x04moov" + bytes(64),
                           "truncated-video", ("invalid box size 4",), name="crafted.mp4"),
    "mp4_ftyp_then_text": Case(lambda _: b"\x00\x00\x00\x14ftypisom\x00\x00\x02\x00isom" + b"hello " * 50,
                               "truncated-video", ("declares",), name="crafted.mp4"),
    "mkv_truncated": Case(lambda w: mkv(w)[: len(mkv(w)) // 2], "truncated-video",
                          ("Matroska Segment declares", "remain"), name="crafted.mkv"),
    "mkv_ebml_header_cut": Case(lambda _: EBML_HEADER_ONLY[:6], "truncated-video", ("EBML header is cut short",),
                                name="crafted.mkv"),
    "mkv_no_segment": Case(lambda _: EBML_HEADER_ONLY + b"\x1f\x43\xb6\x75" + bytes(32), "truncated-video",
                           ("not followed by a Matroska Segment",), name="crafted.mkv"),
    "avi_truncated": Case(lambda w: small_avi(w)[:2000], "truncated-video", ("RIFF header declares",),
                          name="crafted.avi"),
    # over the limits, as declared (nothing decoded)
    "frame_size_10000x10000": Case(lambda w: avi_declaring(w, 10_000, 10_000), "video-limits",
                                   ("10000x10000", "4096 px"), name="crafted.avi"),
    "frame_pixels_over_limit": Case(lambda w: avi_declaring(w, 4000, 2200), "video-limits",
                                    ("4000x2200", "8294400 pixels"), name="crafted.avi"),
    "fps_huge": Case(lambda w: small_avi(w, fps=600), "video-limits", ("600.000 fps", "240.0"),
                     name="crafted.avi"),
    "fps_declared_1e9": Case(lambda w: avi_at_rate(w, 10**9), "video-limits", ("1000000000.000 fps", "240.0"),
                             name="crafted.avi"),
    "fps_too_low": Case(lambda w: small_avi(w, fps=1), "video-limits", ("1.000 fps", "[5.0, 240.0]"),
                        name="crafted.avi"),
    "duration_over_limit": Case(lambda w: small_avi(w, frames=30), "video-limits", ("lasts 1.0 s", "0.5 s"),
                                name="crafted.avi", settings={"max_video_duration_s": 0.5}),
    "one_frame_video": Case(lambda w: small_avi(w, frames=1), "video-limits", ("1 frames", "at least 2"),
                            name="crafted.avi"),
    "zero_frame_video": Case(lambda w: small_avi(w, frames=0), "video-limits", ("0 frames", "at least 2"),
                             name="crafted.avi"),
    # not a video at all, under a video name
    "text_named_mp4": Case(lambda _: b"this is not a video\n" * 20, "not-a-video", ("neither a track bundle",),
                           status=415, name="crafted.mp4"),
    "html_named_mp4": Case(lambda _: b"<!doctype html><html><body><video src=x></video></body></html>",
                           "not-a-video", ("neither a track bundle",), status=415, name="crafted.mp4"),
    "random_bytes_named_mov": Case(lambda _: np.random.default_rng(7).bytes(4096), "not-a-video",
                                   ("neither a track bundle",), status=415, name="crafted.mov"),
    "png_as_video": Case(image(".png"), "not-a-video", ("PNG image",), status=415, name="crafted.mp4"),
    "jpeg_as_video": Case(image(".jpg"), "not-a-video", ("JPEG image",), status=415, name="crafted.mp4"),
    "bmp_as_video": Case(image(".bmp"), "not-a-video", ("BMP image",), status=415, name="crafted.avi"),
    "webp_as_video": Case(image(".webp"), "not-a-video", ("WebP image",), status=415, name="crafted.mkv"),
}

ISSUE_CLASSES = {
    "bundle": ("format_version_shape_2", "height_m_string", "init_rest_pose_shape_2", "raw_member", "encrypted_flag",
               "compression_method_99", "corrupt_deflate", "bomb_declared_2gib", "bomb_total_past_cap", "extra_key",
               "too_many_members", "duplicate_member", "traversal_dotdot", "traversal_absolute",
               "object_array_pickle", "keypoints_nan_xy", "cam_t_inf", "keypoints_strings", "keypoints_complex",
               "fps_zero", "fps_negative", "fps_over_limit", "frame_counts_disagree",
               "frames_over_max_bundle_frames", "zip64_extra_lying_huge", "truncated_central_directory",
               "text_named_npz", "empty_file"),
    "video": ("mp4_trailing_64bit_free_box", "mkv_truncated", "mp4_moov_at_end_cut", "frame_size_10000x10000",
              "zero_frame_video", "text_named_mp4", "duration_over_limit", "fps_declared_1e9", "png_as_video",
              "jpeg_as_video"),
}
"""The case for each class of input issue #13 lists: none may be dropped from the corpus."""

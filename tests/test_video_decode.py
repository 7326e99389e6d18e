"""Decoding: real files (probe, trim, resample, the MP4 named .avi), rotation metadata, truncated/unreadable input."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import SHARED_DATA as DATA
from diffopt_core.errors import VideoError
from diffopt_core.video.decode import DecodeConfig, iter_frames, probe_video, resample_indices

VIDEOS = DATA / "videos"

# (file, width, height, fps, frames) as PROVENANCE.md lists them.
EXPECTED = [
    ("runner_pan.mp4", 1920, 1088, 30.0, 180),
    ("walker_follow.mp4", 960, 540, 23.976, 178),
    ("dribble_handheld.mp4", 1080, 1920, 12.0, 40),
    ("walker_crowd_handheld.avi", 1280, 720, 50.0, 205),
    ("lady_running_handheld.mp4", 854, 480, 30.0, 65),
    ("taiji_static.mp4", 1280, 720, 23.976, 412),
    ("juggle_static.mp4", 1280, 720, 24.0, 247),
]


@pytest.mark.parametrize(("name", "w", "h", "fps", "frames"), EXPECTED)
def test_probe_matches_provenance(name: str, w: int, h: int, fps: float, frames: int) -> None:
    info = probe_video(VIDEOS / name)
    assert info.image_size == (w, h)
    assert info.fps == pytest.approx(fps, abs=1e-3)
    assert info.frame_count == frames
    assert info.rotation_deg == 0


def test_decode_downscaled_portrait() -> None:
    frames = list(iter_frames(VIDEOS / "dribble_handheld.mp4", DecodeConfig(max_side=640, end_s=1.0)))
    assert len(frames) == 12
    assert frames[0].image.shape == (640, 360, 3)  # portrait kept upright, long side 640
    assert frames[0].scale == pytest.approx(3.0)
    assert [f.index for f in frames] == list(range(12))
    assert np.allclose(np.diff([f.time_s for f in frames]), 1 / 12, atol=1e-3)


def test_trim_and_resample_to_lower_rate() -> None:
    frames = list(iter_frames(VIDEOS / "walker_crowd_handheld.avi", DecodeConfig(start_s=0.5, end_s=1.0, fps=20.0)))
    assert len(frames) == 10
    assert np.allclose([f.time_s for f in frames], 0.5 + np.arange(10) / 20, atol=0.011)


def test_resample_indices_variable_frame_rate() -> None:
    # Frames at irregular times (a stall between 0.2 and 0.5 s, then a burst); output at a constant 10 fps.
    ts = np.array([0.0, 0.1, 0.2, 0.5, 0.52, 0.54, 0.6, 0.7])
    idx = resample_indices(ts, 10.0)
    assert idx.tolist() == [0, 1, 2, 2, 3, 3, 6, 7]  # 0.3 repeats 0.2; 0.4 takes 0.5; 0.52 and 0.54 are dropped
    assert resample_indices(ts, 10.0, start_s=0.5, end_s=0.7).tolist() == [3, 6]


def _write_test_video(path: Path, n: int = 10, size: tuple[int, int] = (160, 96)) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, size)
    assert writer.isOpened()
    for _ in range(n):
        img = np.zeros((size[1], size[0], 3), np.uint8)
        img[:20, :40] = 255  # a white block at the top-left corner
        writer.write(img)
    writer.release()


def test_rotation_metadata_is_applied(tmp_path: Path) -> None:
    src = tmp_path / "plain.mp4"
    _write_test_video(src)
    data = bytearray(src.read_bytes())
    tkhd = data.find(b"tkhd")
    assert tkhd > 0 and data[tkhd + 4] == 0  # version-0 track header
    matrix = tkhd + 44
    assert struct.unpack(">9i", data[matrix:matrix + 36]) == (65536, 0, 0, 0, 65536, 0, 0, 0, 1 << 30)
    data[matrix:matrix + 36] = struct.pack(">9i", 0, 65536, 0, -65536, 0, 0, 0, 0, 1 << 30)  # 90 degrees
    rotated = tmp_path / "rotated.mp4"
    rotated.write_bytes(bytes(data))
    info = probe_video(rotated)
    assert info.rotation_deg == 90
    assert info.image_size == (96, 160)
    frame = next(iter_frames(rotated))
    assert frame.image.shape == (160, 96, 3)
    ys, xs = np.nonzero(frame.image[..., 0] > 128)
    # Turned a quarter clockwise, the top-left block is now at the top-right.
    assert ys.max() < 45 and xs.min() > 50


def test_truncated_file_with_index_first(tmp_path: Path) -> None:
    data = (VIDEOS / "walker_follow.mp4").read_bytes()  # moov before mdat: opens, then stops early
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 4])
    with pytest.raises(VideoError, match=r"decoding stopped after \d+ of 178 expected frames"):
        list(iter_frames(cut))


def test_truncated_file_with_index_last(tmp_path: Path) -> None:
    data = (VIDEOS / "dribble_handheld.mp4").read_bytes()  # moov at the end: cannot even open
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(VideoError, match="not a readable video"):
        probe_video(cut)


def test_bad_inputs(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mp4"
    junk.write_text("not a video")
    with pytest.raises(VideoError, match="not a readable video"):
        probe_video(junk)
    with pytest.raises(VideoError, match="no such file"):
        probe_video(tmp_path / "missing.mp4")
    clip = VIDEOS / "dribble_handheld.mp4"
    with pytest.raises(VideoError, match="past the end"):
        list(iter_frames(clip, DecodeConfig(start_s=10.0)))
    with pytest.raises(VideoError, match="not after start"):
        list(iter_frames(clip, DecodeConfig(start_s=2.0, end_s=1.0)))
    with pytest.raises(VideoError, match="over the limit of 20"):
        list(iter_frames(clip, DecodeConfig(max_frames=20)))


def test_trim_after_seek_matches_sequential_decode() -> None:
    # A handheld clip, so neighbouring frames differ (by about 8 grey levels on average at 640 px).
    clip = VIDEOS / "walker_crowd_handheld.avi"
    frames = list(iter_frames(clip, DecodeConfig(start_s=3.0, end_s=3.2)))
    assert len(frames) == 10 and frames[0].time_s == pytest.approx(3.0)
    cap = cv2.VideoCapture(str(clip))
    for _ in range(150):  # frame 150 is at 3.00 s (50 fps)
        cap.grab()
    ok, image = cap.read()
    cap.release()
    assert ok
    small = cv2.resize(image, frames[0].image.shape[1::-1], interpolation=cv2.INTER_AREA)
    assert np.abs(small.astype(int) - frames[0].image.astype(int)).mean() < 1.0

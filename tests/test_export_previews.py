"""Previews: the top-down trajectory PNG and the skeleton overlay video (MP4 over a real video, GIF on a canvas)."""

from __future__ import annotations

import struct
from pathlib import Path

import av

import cv2
import numpy as np
import pytest
from PIL import Image
from test_export_common import SHARED_DATA, real_motion

from diffopt_core.errors import ConfigError, VideoError
from diffopt_core.io.previews import PreviewConfig, plot_trajectory_png, project_joints, write_overlay_video

VIDEO = SHARED_DATA / "videos" / "walker_follow.mp4"


def test_trajectory_png(tmp_path: Path) -> None:
    path = tmp_path / "trajectory.png"
    plot_trajectory_png(real_motion(), path)
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 300
    blue = (img[..., 0] > 150) & (img[..., 2] < 100)  # the trajectory line (tab:blue)
    orange = (img[..., 2] > 200) & (img[..., 0] < 100) & (img[..., 1] > 100)  # the camera path (tab:orange)
    assert blue.sum() > 200 and orange.sum() > 100
    # A walk along +Z drawn as a top view runs vertically; the camera 4 m to the left (+X) lies to the right.
    rows, cols = np.nonzero(blue)
    assert np.ptp(rows) > 2 * np.ptp(cols)
    assert np.nonzero(orange)[1].mean() > cols.mean()


def test_projection_puts_the_pelvis_where_the_camera_looks() -> None:
    m = real_motion()
    uv, front = project_joints(m)
    assert front.all()
    assert np.allclose(uv[:, 0], m.cam_intrinsics[:, 2:], atol=1e-6)


def test_overlay_mp4_on_the_input_video(tmp_path: Path) -> None:
    m = real_motion()
    path = tmp_path / "overlay.mp4"
    n = write_overlay_video(m, path, video=VIDEO, config=PreviewConfig(max_width=320, max_frames=40))
    assert n == 40 and [p.name for p in tmp_path.iterdir()] == ["overlay.mp4"]
    cap = cv2.VideoCapture(str(path))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 40 and abs(cap.get(cv2.CAP_PROP_FPS) - m.fps) < 0.01
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape[1] == 320
    src = cv2.VideoCapture(str(VIDEO))
    ok, first = src.read()
    src.release()
    first = cv2.resize(first, (frame.shape[1], frame.shape[0]), interpolation=cv2.INTER_AREA)
    # The background is the input video; the skeleton (drawn around the image centre) changes the middle.
    h, w = frame.shape[:2]
    corner = np.abs(frame[: h // 5, : w // 5].astype(int) - first[: h // 5, : w // 5].astype(int)).mean()
    middle = np.abs(frame[h // 3: 2 * h // 3, w // 3: 2 * w // 3].astype(int)
                    - first[h // 3: 2 * h // 3, w // 3: 2 * w // 3].astype(int)).max(-1)
    assert corner < 12 and (middle > 80).mean() > 0.005


def _top_level_boxes(path: Path) -> list[str]:
    """The MP4's top-level box types in file order (ISO BMFF: 32-bit size + type; size 1 = 64-bit size)."""
    data, boxes, at = path.read_bytes(), [], 0
    while at + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[at:at + 8])
        if size == 1:
            size = struct.unpack(">Q", data[at + 8:at + 16])[0]
        boxes.append(kind.decode("latin-1"))
        at += size if size else len(data)
    return boxes


def test_overlay_mp4_is_h264_yuv420p_with_the_index_first(tmp_path: Path) -> None:
    """What browsers need to play it as it downloads: H.264, 4:2:0, and moov before mdat (faststart)."""
    m = real_motion()
    path = tmp_path / "overlay.mp4"
    write_overlay_video(m, path, config=PreviewConfig(max_width=320, max_frames=30))
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"
        assert abs(float(stream.average_rate) - m.fps) < 0.01
        frames = list(container.decode(stream))
    W, H = (int(v) for v in m.image_size)
    assert len(frames) == 30 and (frames[0].width, frames[0].height) == (320, round(320 * H / W) // 2 * 2)
    boxes = _top_level_boxes(path)
    assert "moov" in boxes and "mdat" in boxes and boxes.index("moov") < boxes.index("mdat"), boxes


def test_overlay_gif_on_a_blank_canvas(tmp_path: Path) -> None:
    path = tmp_path / "overlay.gif"
    n = write_overlay_video(real_motion(), path, config=PreviewConfig(max_width=200, max_frames=12))
    gif = Image.open(path)
    assert n == 12 and gif.n_frames == 12 and gif.size[0] == 200
    gif.seek(5)
    frame = np.asarray(gif.convert("RGB"))
    assert (frame.max(-1) > 200).sum() > 20, "the skeleton is drawn"


def test_bad_inputs(tmp_path: Path) -> None:
    m = real_motion()
    with pytest.raises(ConfigError, match=r"\.mp4 or \.gif"):
        write_overlay_video(m, tmp_path / "x.avi")
    with pytest.raises(VideoError, match="cannot open"):
        write_overlay_video(m, tmp_path / "x.mp4", video=tmp_path / "missing.mp4")
    with pytest.raises(ConfigError, match="max_width"):
        write_overlay_video(m, tmp_path / "x.mp4", config=PreviewConfig(max_width=4))

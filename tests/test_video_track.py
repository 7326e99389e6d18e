"""The whole front-end on the real clips (trimmed to fit the test budget), the CLI, frames without a person."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import SHARED_DATA as DATA
from diffopt_core.cli import main
from diffopt_core.errors import VideoError
from diffopt_core.io.bundle import load_bundle
from diffopt_core.video.decode import DecodeConfig
from diffopt_core.video.track import TrackConfig, track_video, track_video_detailed

VIDEOS = DATA / "videos"

if importlib.util.find_spec("mediapipe") is None:
    if os.environ.get("CI"):
        raise RuntimeError("CI must install the video extra: pip install -e '.[video]' (mediapipe==0.10.14)")
    pytest.skip("optional extra 'video' (mediapipe==0.10.14) is not installed", allow_module_level=True)


def _track(name: str, end_s: float, **kw):
    return track_video_detailed(VIDEOS / name, TrackConfig(decode=DecodeConfig(end_s=end_s), **kw))


def test_static_clip_is_static() -> None:
    r = _track("juggle_static.mp4", 1.0)
    s = r.summary()
    assert s["frames"] == 24
    assert s["person_share"] > 0.95 and s["mean_keypoint_conf"] > 0.8
    assert r.camera.static and s["camera_max_rotation_deg"] < 0.3
    assert np.allclose(r.bundle.cam_t, 0.0)
    # Static camera: every frame has the same world-to-camera rotation, world +Y along the estimated up.
    assert np.allclose(r.bundle.cam_R, r.bundle.cam_R[0])
    assert np.allclose(r.bundle.cam_R[0] @ [0, 1.0, 0], r.up_cam0)
    # The juggler stands facing the camera: pelvis forward (+Z) points back at the camera (-z), pelvis up is -y.
    R0 = r.bundle.init_local_rotmats[:, 0]
    assert np.median(R0[:, 2, 2]) < -0.8 and np.median(R0[:, 1, 1]) < -0.8
    assert 1.5 < np.median(r.bundle.init_root_cam[:, 2]) < 8.0  # metres in front of the camera


def test_panning_clip_moves() -> None:
    r = _track("runner_pan.mp4", 1.2)
    assert r.summary()["person_share"] > 0.95
    assert not r.camera.static and r.camera.motion == "moving"
    assert r.camera.max_rotation_deg > 1.0
    # Keypoints in full-resolution pixels of the 1920x1088 frame, on the runner (image middle band).
    kp = r.bundle.keypoints
    assert r.bundle.image_size == (1920, 1088)
    assert 200 < np.nanmedian(kp[..., 0]) < 1700 and 100 < np.nanmedian(kp[..., 1]) < 1000


def test_following_clip_moves_at_a_metric_pace() -> None:
    """The camera follows a walker down a gravel road: the road under it gives the translation its scale in metres,
    a slow walking pace (he takes about 0.8 steps/s), along the road (the camera's +z)."""
    r = _track("walker_follow.mp4", 3.0)
    assert not r.camera.static and r.camera.motion == "moving"
    assert r.camera.translating.mean() > 0.5  # a forward dolly: parallax, not a rotation
    assert r.bundle.cam_t_metric and r.camera_scale["source"] == "floor"
    assert r.camera_scale["frames_measured"] > 0.5 * r.bundle.num_frames
    C = -np.einsum("tji,tj->ti", r.bundle.cam_R, r.bundle.cam_t)
    C0 = C @ r.bundle.cam_R[0].T  # in the first camera's axes
    speed = np.linalg.norm(C0[-1] - C0[0]) / (r.bundle.num_frames / r.bundle.fps)
    assert 0.3 < speed < 1.5
    assert C0[-1, 2] - C0[0, 2] > 0.8 * np.linalg.norm(C0[-1] - C0[0])


@pytest.mark.slow
def test_the_bundle_carries_the_subjects_shape_with_a_plausible_height() -> None:
    """The shape comes from MediaPipe's metric landmarks (`video.subject`), not the mean body (1.82 m tall)."""
    from diffopt_core.body.model import load_body

    r = _track("juggle_static.mp4", 1.0)
    shape = r.bundle.body_shape
    assert shape is not None and shape.shape == (load_body().num_shape,) and np.abs(shape).max() > 0.05
    subject = r.summary()["subject"]
    assert 1.4 < subject["height_m"] < 2.0 and subject["height_source"] == "landmarks"
    assert abs(load_body().height(shape) - subject["height_m"]) < 1e-9 and r.bundle.height_m is None
    legs = [subject["bones"][f"{side}_{part}"] for side in ("left", "right") for part in ("thigh", "shin")]
    assert all(b["frames"] >= 12 and abs(b["residual_mm"]) < 100 for b in legs)  # the juggler's legs are in view


def test_frames_without_person_have_zero_confidence(tmp_path: Path) -> None:
    # 8 black frames, then 12 frames of the juggler.
    cap = cv2.VideoCapture(str(VIDEOS / "juggle_static.mp4"))
    path = tmp_path / "gap.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 24, (640, 360))
    for i in range(20):
        ok, frame = cap.read()
        assert ok
        small = cv2.resize(frame, (640, 360))
        writer.write(np.zeros_like(small) if i < 8 else small)
    writer.release()
    cap.release()
    bundle = track_video(path)
    kp = bundle.keypoints
    assert kp.shape == (20, 17, 3)
    assert np.all(kp[:8, :, 2] == 0.0)  # x, y of undetected keypoints are ignored (docs/bundle.md)
    assert (kp[12:, :, 2].mean(1) > 0.5).all()
    assert np.isfinite(bundle.init_local_rotmats).all()
    assert np.allclose(bundle.init_local_rotmats[:8], bundle.init_local_rotmats[8])


def test_no_person_at_all_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (320, 240))
    for i in range(6):
        writer.write(np.full((240, 320, 3), 40 * i, np.uint8))
    writer.release()
    with pytest.raises(VideoError, match="a person was found in 0 of 6 frames"):
        track_video(path)


def test_cli_track_writes_bundle_and_preview(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "dribble.npz"
    code = main(["track", str(VIDEOS / "dribble_handheld.mp4"), "--out", str(out), "--end", "1.0",
                 "--fov", "65", "--max-side", "480"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    bundle = load_bundle(out)
    assert bundle.num_frames == summary["frames"] == 12
    assert bundle.image_size == (1080, 1920)  # portrait
    assert bundle.cam_intrinsics[0, 0] == pytest.approx(960.0 / np.tan(np.radians(32.5)))
    assert summary["person_share"] > 0.9
    sheet = cv2.imread(summary["preview"])
    assert sheet is not None and sheet.shape[0] > 100 and sheet.shape[1] == 4 * 320


def test_cli_track_bad_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00" * 1000)
    assert main(["track", str(junk), "--out", str(tmp_path / "b.npz")]) == 2
    assert "not a readable video" in capsys.readouterr().err


NOISE = ("XNNPACK", "absl::InitializeLog", "W0000", "GetPrototype")
"""What TFLite, absl (C++) and protobuf print while MediaPipe runs."""


@pytest.mark.slow
def test_the_console_shows_a_bar_with_an_eta_and_no_third_party_noise_unless_verbose(tmp_path: Path) -> None:
    """Fresh processes: the native libraries print their lines once per process, so an earlier test in this one
    could hide them."""
    cmd = [sys.executable, "-m", "diffopt_core.cli", "track", str(VIDEOS / "juggle_static.mp4"), "--end", "0.5",
           "--fps", "10", "--out", str(tmp_path / "b.npz")]
    quiet, verbose = (subprocess.run(cmd + extra, capture_output=True, text=True, timeout=300, check=True)
                      for extra in ([], ["--verbose"]))
    assert [w for w in NOISE if w in verbose.stderr], "the check must see the noise it silences"
    assert [w for w in NOISE if w in quiet.stderr] == [], quiet.stderr
    assert re.search(r"track 5/5 +100%\|.*\| 00:\d\d elapsed, ETA 00:00", quiet.stderr), quiet.stderr
    assert json.loads(quiet.stdout)["frames"] == 5  # stdout stays the summary alone


def test_unshipped_model_is_refused() -> None:
    from diffopt_core.video.keypoints import PoseConfig, PoseEstimator

    with pytest.raises(VideoError, match="only the full model"):
        PoseEstimator(PoseConfig(model_complexity=0), (640, 360), 30.0)


@pytest.mark.slow
def test_a_video_run_records_its_tracking_config(tmp_path: Path) -> None:
    from diffopt_core.jobspec import PipelineOptions
    from diffopt_core.pipeline import run_pipeline

    options = PipelineOptions(preset="fast", fps=12.0, trim_end_s=1.0, exports=("report",), height_m=1.75,
                              fit_overrides={"iters": {"warmup": 2, "guidance": 1, "finetune": 1}})
    artifacts = run_pipeline(VIDEOS / "juggle_static.mp4", tmp_path, options)
    assert [a.name for a in artifacts] == ["motion.npz", "bundle.npz", "contact_sheet.png", "report.json"]
    assert load_bundle(tmp_path / "bundle.npz").num_frames == 12  # the track itself, refittable
    sheet = cv2.imread(str(tmp_path / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 100 and sheet.std() > 10
    report = json.loads((tmp_path / "report.json").read_text())
    summary = report["track"]  # the tracking summary: camera class, share of frames with a person
    assert summary["camera_motion"] in ("static", "near-static") and summary["camera_static"] is True
    assert summary["person_share"] > 0.9 and summary["frames"] == 12 and summary["mean_keypoint_conf"] > 0.3
    track = report["config"]["track"]
    assert report["input_kind"] == "video" and report["config"]["options"]["fps"] == 12.0
    assert track["decode"]["fps"] == 12.0 and track["decode"]["end_s"] == 1.0  # the job's trim and rate
    assert track["fov_deg"] == TrackConfig().fov_deg and report["fit"]["frames"] == 12
    subject = report["subject"]  # the stated height, the shape's proportions from the video, the residuals
    assert subject["source"] == "video" and subject["height_source"] == "stated" and track["height_m"] == 1.75
    assert abs(subject["height_m"] - 1.75) < 0.005 and len(subject["bones"]) == 11
    bundle = load_bundle(tmp_path / "bundle.npz")
    assert bundle.height_m == 1.75 and np.allclose(bundle.body_shape, subject["body_shape"])

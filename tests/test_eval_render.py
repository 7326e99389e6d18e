"""The rendered-video benchmark: the Blender scene, the camera convention, the cache, the front-end on pixels.

The render tests need Blender (`apt-get install -y --no-install-recommends blender python3-numpy`; scripts/test.sh
installs it) and the video extra (MediaPipe); they skip with the reason otherwise. Each renders 20 frames of one
held-out clip at 640x360 (about 20-40 s on the 2-core machine, Blender's start included).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from diffopt_core.body.model import load_body
from diffopt_core.eval.clips import load_mocap_clip, segments
from diffopt_core.eval.render import (CAMERA_PRESETS, RenderConfig, blender_camera_keys, render_segment,
                                      true_camera, truth_motion, write_png)
from diffopt_core.eval.render_bench import camera_errors
from diffopt_core.eval.scenario import TrueCamera

BLENDER = shutil.which("blender")
CLIP = Path(__file__).resolve().parents[2] / "shared/data/mocap/bandai/dataset-2/dataset-2_walk-turn-left_normal_030.bvh.gz"
needs_blender = pytest.mark.skipif(
    BLENDER is None, reason="blender is not on PATH (apt-get install -y --no-install-recommends blender python3-numpy)")
needs_clip = pytest.mark.skipif(not CLIP.is_file(), reason=f"held-out clip {CLIP} is not here (../shared/data)")
FAST = RenderConfig()


def _segment(frames: int = 20):  # type: ignore[no-untyped-def]
    clip = load_mocap_clip(CLIP)
    return segments(clip, 30.0, "trimmed", trimmed_len=frames)[0]


def _rot(axis: np.ndarray, deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(deg) * axis).as_matrix()


def test_blender_camera_keys_look_where_the_opencv_camera_looks() -> None:
    # A camera at (0, 1.5, -4) looking at the origin (+Z in the core's world): OpenCV z forward -> Blender's -z.
    from diffopt_core.eval.camera_path import look_at
    from scipy.spatial.transform import Rotation

    c = np.array([[0.0, 1.5, -4.0]])
    R = look_at(c, np.zeros((1, 3)))
    loc, quat = blender_camera_keys(TrueCamera(R=R, t=-np.einsum("tij,tj->ti", R, c), centres=c,
                                               intrinsics=np.array([[500.0, 500.0, 320.0, 180.0]]), slam_scale=1.0))
    w, x, y, z = quat[0]
    R_b = Rotation.from_quat([x, y, z, w]).as_matrix()  # Blender world from Blender camera
    assert np.allclose(loc[0], [0.0, 4.0, 1.5])  # core (x, y, z) -> Blender (x, -z, y)
    forward_b = -R_b[:, 2]  # Blender cameras look down their -Z
    target_b = -np.array(loc[0])
    assert np.allclose(forward_b, target_b / np.linalg.norm(target_b), atol=1e-9)
    assert R_b[2, 1] > 0.9  # the camera's +Y (image up) is Blender's +Z (world up)


def test_camera_errors_are_zero_for_the_truth_and_see_a_scaled_rotated_copy() -> None:
    T = 40
    centres = np.c_[np.linspace(0, 3, T), np.full(T, 1.4), np.linspace(0, 1, T)]
    R = np.stack([_rot(np.array([0.0, 1.0, 0.0]), a) for a in np.linspace(0, 20, T)])
    truth = TrueCamera(R=R, t=-np.einsum("tij,tj->ti", R, centres), centres=centres,
                       intrinsics=np.zeros((T, 4)), slam_scale=1.0)
    e = camera_errors(R, truth.t, truth)
    assert e["rot_deg"] < 1e-6 and e["dir_deg"] < 1e-6 and abs(e["scale"] - 1) < 1e-9 and e["ate_m"] < 1e-9
    Q = _rot(np.array([0.3, 0.9, 0.1]) / np.linalg.norm([0.3, 0.9, 0.1]), 50.0)  # another world, half the size
    c2 = 0.5 * centres @ Q.T + 7.0
    R2 = np.einsum("tij,kj->tik", R, Q)  # R_cam_from_world2 = R @ Q^T
    e2 = camera_errors(R2, -np.einsum("tij,tj->ti", R2, c2), truth)
    assert e2["rot_deg"] < 1e-6 and e2["dir_deg"] < 1e-4 and abs(e2["scale"] - 0.5) < 1e-6
    assert abs(e2["path_ratio"] - 0.5) < 1e-2


def test_png_writer_round_trips() -> None:
    cv2 = pytest.importorskip("cv2")
    import tempfile

    img = (np.random.default_rng(0).random((17, 23, 3)) * 255).astype(np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        write_png(Path(tmp) / "a.png", img)
        back = cv2.imread(str(Path(tmp) / "a.png"))[..., ::-1]
    assert np.array_equal(back, img)


@needs_clip
def test_presets_keep_the_pelvis_in_the_image() -> None:
    from diffopt_core.geometry.arrays import project_points
    from diffopt_core.eval.ground_truth import build_ground_truth

    seg = _segment(60)
    truth = build_ground_truth(seg.clip, 30.0, seg.start, seg.length)
    for preset in CAMERA_PRESETS:
        cam = true_camera(truth, preset, FAST, seed=0)
        uv, depth = project_points(truth.joints_world[:, :1], cam.R, cam.t, cam.intrinsics)
        assert (depth > 1.0).all(), preset
        assert (uv[..., 0] > 0).all() and (uv[..., 0] < 640).all() and (uv[..., 1] > 0).all() \
            and (uv[..., 1] < 360).all(), preset
        if preset in ("static", "pan"):
            assert np.ptp(cam.centres, axis=0).max() < 1e-6, preset
        m = truth_motion(truth, cam, FAST, load_body())
        assert m.joints_world.shape == truth.joints_world.shape


@pytest.mark.slow
@needs_blender
@needs_clip
def test_twenty_rendered_frames_through_the_front_end(tmp_path: Path) -> None:
    pytest.importorskip("mediapipe")
    from diffopt_core.eval.render_bench import detection_share, pelvis_track_error_px, track_rendered

    seg = _segment(20)
    r = render_segment(seg, "follow", 0, tmp_path, FAST)
    assert r.video.is_file() and r.meta["frames"] == 20 and r.meta["render_fps"] > 0
    with np.load(r.folder / "truth.npz") as z:
        assert z["joints_world"].shape == (20, 22, 3) and z["cam_R"].shape == (20, 3, 3)
    again = render_segment(seg, "follow", 0, tmp_path, FAST)  # cached: the same file, no Blender run
    assert again.sha256 == r.sha256 and again.meta["wall_s"] == r.meta["wall_s"]
    bundle, info = track_rendered(r)
    assert bundle.num_frames == 20
    assert detection_share(bundle) >= 0.9, info["summary"]
    # The camera convention end to end: the true pelvis, projected with the known intrinsics, lands on MediaPipe's
    # hips (the canonical pelvis sits a few cm above the hip line: 25 px is ~10 cm at this distance).
    assert pelvis_track_error_px(bundle, r.truth.joints_world, r.camera) < 25.0
    # The runner on the same cache (no new render, the bundle reused): records, the JSON, a rerun that skips them.
    from diffopt_core.eval.render_bench import RenderBenchConfig, load_records, run_render_bench

    cfg = RenderBenchConfig(presets=("follow",), frames=20, methods=("init",))
    out = tmp_path / "results.json"
    records = run_render_bench([str(CLIP)], cfg, FAST, tmp_path, out, None, {})
    assert [r["method"] for r in records] == ["front-end camera", "init"]
    assert records[1]["error"] is None and records[1]["metrics"]["local"]["mpjpe"] < 250.0
    assert records[0]["video_sha256"] == r.sha256
    again = run_render_bench([str(CLIP)], cfg, FAST, tmp_path, out, None, {})
    assert len(again) == 2 and load_records(out)[1]["complete"]


@pytest.mark.slow
@needs_blender
@needs_clip
def test_same_seed_same_video(tmp_path: Path) -> None:
    seg = _segment(8)
    a = render_segment(seg, "pan", 3, tmp_path / "a", FAST)
    b = render_segment(seg, "pan", 3, tmp_path / "b", FAST)
    assert a.sha256 == b.sha256


def test_render_bench_without_blender_exits_2_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from diffopt_core.cli import main

    code = main(["render-bench", "--clips", str(CLIP), "--blender", "no-such-blender-here",
                 "--json", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "no-such-blender-here" in err and "apt-get install" in err
    assert not (tmp_path / "x.json").exists()


def test_a_bad_fit_override_is_refused_before_any_video(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from diffopt_core.cli import main

    code = main(["render-bench", "--clips", str(CLIP), "--overrides", '{"camera_reg": 10}',
                 "--json", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert code != 0 and "unknown option 'camera_reg'" in err and "weights" in err
    assert not (tmp_path / "x.json").exists()


def _record(method: str, preset: str, g: float, path: float) -> dict:
    cam = {"rot_deg": 0.1, "dir_deg": 2.0, "scale": 1.0, "path_ratio": 0.9, "path_m": 1.0, "true_path_m": 1.1,
           "ate_m": 0.01}
    fams = {"local": {"mpjpe": 90.0, "pa_mpjpe": 50.0}, "glamr": {"g_mpjpe": g},
            "emdb2": {k: 1.0 for k in ("w_mpjpe100", "wa_mpjpe100", "rte_pct", "jitter_10ms3", "foot_sliding")},
            "plausibility": {"foot_skating": 1.0, "reprojection_px": 3.0}}
    return {"clip": "bandai/x/dataset-2_walk_a.bvh.gz", "preset": preset, "seed": 0, "method": method,
            "video_sha256": "ab" * 32, "render_fps": 1.2, "render_wall_s": 50.0, "track_s": 10.0, "detected": 1.0,
            "pelvis_px": 2.0, "true_pelvis_path_m": 2.0, "camera": cam, "seconds": 5.0, "error": None,
            "metrics": None if method == "front-end camera" else fams, "pelvis_path_m": path}


def test_tables_list_every_clip_preset_and_the_follow_checks() -> None:
    from diffopt_core.eval import render_bench as RB

    recs = [_record(m, p, g, path) for p in ("follow", "static") for m, g, path in
            (("front-end camera", 0.0, 0.0), ("init", 200.0, 2.2), ("diffopt", 100.0, 1.9))]
    md = RB.markdown(recs, {"wall_s": 100.0})
    assert "| walk_a | follow (0) | abababababab | 1.20 | 75 | 100 |" in md
    assert "90.0 / 100.0" in md and "Means over clips, preset `static`" in md
    checks = RB.follow_checks(recs)
    assert "| walk_a | 1.10 | 0.90 | 0.90 | 2.00 | 1.10 | 0.95 | 0.50 |" in checks
    synth = {"bandai/x/dataset-2_walk_a.bvh.gz": {"diffopt": {"local": {"mpjpe": 50.0}, "glamr": {"g_mpjpe": 70.0}}}}
    cmp = RB.compare_table(recs, synth)
    assert "| walk_a | diffopt | 50.0 / 70.0 | 90.0 / 100.0 | 90.0 / 100.0 |" in cmp


def test_render_focal_is_the_front_ends_default_so_no_intrinsics_are_passed() -> None:
    pytest.importorskip("cv2")
    from diffopt_core.eval.render import focal_px
    from diffopt_core.video.track import DEFAULT_FOV_DEG, default_intrinsics

    cfg = RenderConfig()
    K = default_intrinsics(cfg.image_size, DEFAULT_FOV_DEG)
    assert np.allclose(K, [focal_px(cfg), focal_px(cfg), cfg.image_size[0] / 2, cfg.image_size[1] / 2])

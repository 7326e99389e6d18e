"""diffopt_core.pipeline: input-kind detection, trimming, option checks, atomic artifact writes, the one report.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import bundle_bytes
from diffopt_core.errors import ConfigError, MissingToolError
from diffopt_core.io.bundle import load_bundle
from diffopt_core.jobspec import PipelineOptions, detect_input_kind
from diffopt_core.pipeline import eta_seconds, run_pipeline, trim_bundle, write_artifact


def test_kind_is_told_by_content_not_name(tmp_path: Path, shared_data: Path) -> None:
    (tmp_path / "bundle.mp4").write_bytes(bundle_bytes())
    assert detect_input_kind(tmp_path / "bundle.mp4") == "bundle"
    assert detect_input_kind(shared_data / "videos" / "walker_crowd_handheld.avi") == "video"


def test_trim_keeps_frames_in_the_window_and_every_per_frame_array(tmp_path: Path) -> None:
    (tmp_path / "b.npz").write_bytes(bundle_bytes(frames=30, fps=10.0))
    b = load_bundle(tmp_path / "b.npz")
    t = trim_bundle(b, 0.5, 2.0)  # frames 5..19
    assert t.num_frames == 15 and t.cam_R.shape[0] == t.cam_t.shape[0] == t.cam_intrinsics.shape[0] == 15
    np.testing.assert_array_equal(t.keypoints, b.keypoints[5:20])
    np.testing.assert_array_equal(t.init_local_rotmats, b.init_local_rotmats[5:20])
    assert trim_bundle(b, None, None) is b
    with pytest.raises(ConfigError, match="keeps 1 of 30 frames"):
        trim_bundle(b, 2.9, None)


def test_options_are_checked() -> None:
    with pytest.raises(ConfigError, match="unknown export"):
        PipelineOptions(exports=("npz", "obj")).validate()
    with pytest.raises(ConfigError, match="outside"):
        PipelineOptions(fps=241.0).validate()
    PipelineOptions().validate()


def test_an_uninstalled_body_fails_before_any_work(tmp_path: Path) -> None:
    (tmp_path / "in.npz").write_bytes(bundle_bytes())
    with pytest.raises(ConfigError, match=r"body model 'smpl' is not installed: looked for .*bodies/smpl\.npz"):
        run_pipeline(tmp_path / "in.npz", tmp_path / "out", PipelineOptions(body_model="smpl"),
                     body_dir=tmp_path / "bodies")
    assert not (tmp_path / "out").exists()


def test_fbx_without_blender_fails_before_any_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "in.npz").write_bytes(bundle_bytes())
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    with pytest.raises(MissingToolError, match="blender: not found on PATH; the fbx export needs it") as info:
        run_pipeline(tmp_path / "in.npz", tmp_path / "out", PipelineOptions(exports=("npz", "fbx")))
    assert info.value.tool == "blender" and info.value.code == "tool_missing"
    assert "apt-get install -y --no-install-recommends blender python3-numpy" in str(info.value)
    assert not (tmp_path / "out").exists()


def test_artifacts_appear_only_when_complete(tmp_path: Path) -> None:
    def failing(p: Path) -> None:
        p.write_bytes(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_artifact(tmp_path, "motion.glb", failing)
    assert list(tmp_path.iterdir()) == []
    art = write_artifact(tmp_path, "report.json", lambda p: p.write_text("{}"))
    assert art.media_type == "application/json" and art.path.read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_run_and_fit_write_one_report_with_the_whole_config(tmp_path: Path) -> None:
    from diffopt_core.cli import main

    (tmp_path / "in.npz").write_bytes(bundle_bytes())
    iters = {"warmup": 2, "guidance": 1, "finetune": 1}
    run_pipeline(tmp_path / "in.npz", tmp_path / "run",
                 PipelineOptions(preset="fast", exports=("report", "bvh"), fit_overrides={"iters": iters}, rig="ue5"))
    assert main(["fit", str(tmp_path / "in.npz"), "--out", str(tmp_path / "fit"), "--preset", "fast",
                 "--iters", "2", "1", "1", "--quiet"]) == 0
    run, fit = (json.loads((tmp_path / d / "report.json").read_text()) for d in ("run", "fit"))
    assert set(run) == set(fit) == {"input_kind", "config", "track", "subject", "fit"}
    assert run["input_kind"] == fit["input_kind"]
    assert run["track"] is None and fit["track"] is None
    # a bundle without a shape: the mean body, at its own height (1.82 m) since the bundle states none
    assert run["subject"] == fit["subject"] == {"source": "bundle", "body_shape": None, "height_source": "mean",
                                                "height_m": pytest.approx(1.8233, abs=1e-3)}
    assert set(run["config"]) == set(fit["config"]) == {"options", "track", "fit", "sds", "glb", "fbx", "bvh"}
    assert run["config"]["track"] is None and run["input_kind"] == "bundle"  # a bundle: nothing was tracked
    assert run["config"]["fit"] == fit["config"]["fit"] and run["config"]["fit"]["iters"] == iters
    assert run["config"]["sds"] == fit["config"]["sds"] and run["config"]["sds"]["t_max"] > 0
    assert run["config"]["bvh"]["sidecar"] is False and fit["config"]["bvh"] is None  # only what was written
    assert run["config"]["options"]["rig"] == run["config"]["bvh"]["rig"] == "ue5"  # the rig is recorded ...
    assert "JOINT spine_01" in (tmp_path / "run" / "motion.bvh").read_text()  # ... and used
    assert json.loads((tmp_path / "run" / "motion.bvh.json").read_text())["rig"] == "ue5"
    assert set(run["fit"]) == set(fit["fit"]) and run["fit"]["stages"]



def test_time_left_is_the_average_rate_and_unknown_at_first() -> None:
    assert eta_seconds(30.0, 0.25) == pytest.approx(90.0)  # a quarter in 30 s: three quarters in 90 s
    assert eta_seconds(100.0, 1.0) == 0.0
    assert eta_seconds(1.0, 0.5) is None and eta_seconds(60.0, 0.001) is None  # too early to tell


def test_diffopt_run_shows_stage_elapsed_and_eta_and_the_warnings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """The command line's wiring of the pipeline's callbacks: one bar on stderr, the artifacts alone on stdout."""
    import diffopt_core.pipeline as pipeline
    from diffopt_core.cli import main
    from diffopt_core.pipeline import ArtifactFile, PipelineProgress

    def fake(input_path, out_dir, options, on_progress=None, on_report=None, **_):  # noqa: ANN001, ANN003, ANN202
        for i in range(1, 5):
            on_progress(PipelineProgress("fit:warmup", i / 4, i, 4))
        on_report({"warnings": ["the camera barely moves"]})
        return [ArtifactFile("motion.npz", Path(out_dir) / "motion.npz", "application/x-npz")]

    monkeypatch.setattr(pipeline, "run_pipeline", fake)
    assert main(["run", str(tmp_path / "in.npz"), "--out", str(tmp_path / "out"), "--threads", "1"]) == 0
    out, err = capsys.readouterr()
    assert out.strip() == str(tmp_path / "out" / "motion.npz")
    assert "warning: the camera barely moves" in err
    assert "fit:warmup 4/4" in err and "100%" in err and "elapsed, ETA" in err

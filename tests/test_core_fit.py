"""The three-stage fit on synthetic bundles made from a real mocap clip (CMU 02_01, a walk) projected through a
known, moving camera. Iteration counts are small so the suite stays fast; the thresholds still fail a broken
optimiser (a fit that ignores the 2D keypoints does not beat its own initialisation)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import SHARED_DATA as SHARED
from diffopt_core.errors import CancelledError
from diffopt_core.eval.clips import load_mocap_clip
from diffopt_core.eval.metrics import mpjpe
from diffopt_core.eval.protocols import g_mpjpe
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import KeypointNoiseConfig, SlamConfig, scenario_preset
from diffopt_core.fit import fit, fit_preset, initial_motion
from diffopt_core.io.bundle import save_bundle
from diffopt_core.io.motion import load_motion
from diffopt_core.odometer import load_default_odometer

WALK = SHARED / "mocap" / "cmu" / "asfamc" / "02" / "02_01.amc.gz"
ITERS = {"warmup": 60, "guidance": 40, "finetune": 60}


def quick(**overrides):
    return fit_preset("fast", iters=overrides.pop("iters", ITERS), use_prior=overrides.pop("use_prior", False),
                      **overrides)


@pytest.fixture(scope="module")
def clip():
    return load_mocap_clip(WALK)


@pytest.fixture(scope="module")
def clean_scene(clip):
    """Clean 2D keypoints and an exact (but scaled) camera; regressor-like noise on the initial poses."""
    cfg = scenario_preset("emdb-like")
    cfg = replace(cfg, keypoints=KeypointNoiseConfig(sigma_px_per_1000=1.0, outlier_rate=0.0, swap_rate=0.0,
                                                     occlusion_rate=0.0, frame_dropout_rate=0.0),
                  slam=SlamConfig(drift_fraction=0.0, rot_drift_deg_per_s=0.0))
    return make_scenario(clip, cfg, seed=0, start=0, num_frames=60)


@pytest.fixture(scope="module")
def noisy_scene(clip):
    """The emdb-like preset (noisy poses and keypoints, a drifting SLAM camera) with the SLAM translation 2.5x
    too long, so that the input's scale is clearly wrong (seed 1 draws 1.1 from the preset's range)."""
    cfg = scenario_preset("emdb-like")
    cfg = replace(cfg, slam=replace(cfg.slam, scale_range=(2.5, 2.5)))
    return make_scenario(clip, cfg, seed=1, start=0, num_frames=60)


@pytest.mark.slow
def test_clean_bundle_fit_recovers_the_motion(clean_scene):
    gt = clean_scene.truth.joints_world
    init = initial_motion(clean_scene.bundle).joints_world
    result = fit(clean_scene.bundle, quick())
    pred = result.motion.joints_world
    assert mpjpe(pred, gt) < 0.7 * mpjpe(init, gt)
    # Globally the fit is judged against its own start (the body start, the fit's default). Against the heuristic
    # start it wins on the held-out benchmark's mean (docs/benchmarks.md, "The current fit"), not on every scene:
    # a scene whose body-based SLAM scale is off can end behind the heuristic start.
    own_start = initial_motion(clean_scene.bundle, quick(), odometer=load_default_odometer()).joints_world
    assert g_mpjpe(pred, gt) < g_mpjpe(own_start, gt)
    assert result.report["reprojection_px"] < 15.0


def _root_error(joints: np.ndarray, gt: np.ndarray) -> float:
    """Global root error: the pelvis under the glamr alignment (first frame's heading and position), mm."""
    from diffopt_core.eval.protocols import glamr_errors

    return float(np.nanmean(glamr_errors(joints[:, :1], gt[:, :1], joints, gt, None, None, None, 250)))


@pytest.mark.slow
def test_noisy_bundle_fit_improves_reprojection_and_global_error(noisy_scene):
    """Against the input as given (per-frame poses placed by the perspective solve, SLAM camera at its own
    scale), the fit cuts the reprojection error and the global root error; against its own start (scale already
    recovered from the feet) it must not drift away."""
    from unittest import mock

    from diffopt_core.fit import start as fit_start

    b = noisy_scene.bundle
    gt = noisy_scene.truth.joints_world
    m0 = initial_motion(b)
    with mock.patch.object(fit_start, "stance_foot_scale", lambda *_: 1.0):
        raw = initial_motion(b)
    result = fit(b, quick())
    m = result.motion
    assert result.report["reprojection_px"] < 0.8 * _reprojection(m0, b)
    assert _root_error(m.joints_world, gt) < 0.7 * _root_error(raw.joints_world, gt)
    assert _root_error(m.joints_world, gt) < 1.5 * _root_error(m0.joints_world, gt)


def _reprojection(m, bundle) -> float:
    from diffopt_core.fit.optimize import reprojection_error_px

    return reprojection_error_px(m, bundle)


@pytest.mark.slow
def test_same_seed_same_result_and_other_seed_differs(noisy_scene):
    it = {"warmup": 5, "guidance": 3, "finetune": 3}
    # Bit for bit, on two threads (the suite's), and the first fit in a process too: loading the shipped odometer
    # inside the first fit once drew from the seeded generator and moved that fit's joints by 0.18 m.
    a = fit(noisy_scene.bundle, quick(iters=it, seed=3)).motion
    b = fit(noisy_scene.bundle, quick(iters=it, seed=3)).motion
    np.testing.assert_array_equal(a.joints_world, b.joints_world)
    c = fit(noisy_scene.bundle, quick(iters=it, seed=4)).motion
    assert np.abs(a.joints_world - c.joints_world).max() > 1e-3


@pytest.mark.slow
def test_progress_reports_every_stage_and_cancel_stops(noisy_scene):
    seen = []
    fit(noisy_scene.bundle, quick(iters={"warmup": 12, "guidance": 12, "finetune": 12}), on_progress=seen.append)
    assert [s for s in dict.fromkeys(p.stage for p in seen)] == ["warmup", "guidance", "finetune"]
    fractions = [p.fraction for p in seen]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    calls = iter(range(1000))
    with pytest.raises(CancelledError, match="cancelled during guidance"):
        fit(noisy_scene.bundle, quick(iters={"warmup": 5, "guidance": 5, "finetune": 5}),
            should_cancel=lambda: next(calls) >= 7)


def test_prior_off_is_said_never_pretended(noisy_scene):
    result = fit(noisy_scene.bundle, quick(iters={"warmup": 2, "guidance": 2, "finetune": 2}))
    assert result.report["prior"] == {"used": False, "name": None}
    assert result.report["odometer"] == "diffopt-odometer-bandai+cmu"  # the shipped one, named by its data
    assert any("motion prior OFF" in w for w in result.report["warnings"])
    assert result.motion.prior_used is False


@pytest.mark.parametrize("ablation", [
    {"motion_representation": "tensors"}, {"single_stage": True}, {"skip_warmup": True}, {"skip_finetune": True},
])
def test_every_ablation_runs(noisy_scene, ablation):
    result = fit(noisy_scene.bundle, quick(iters={"warmup": 3, "guidance": 3, "finetune": 3}, **ablation))
    assert np.isfinite(result.motion.joints_world).all()
    assert result.report["stages"]


def test_the_root_anchor_in_stage_2_keeps_sds_from_carrying_the_root_away(noisy_scene):
    """Without stage 3 nothing else brings the root back (the `no-finetune` ablation): anchored in stage 2 as in
    stages 1 and 3 (`guidance_root_anchor` = 1), its path stays by the start's; with the paper's articulation-only
    anchor (0) the prior moves it."""
    from diffopt_core.prior import load_default_prior

    prior, odometer = load_default_prior(), load_default_odometer()
    iters = {"warmup": 60, "guidance": 80, "finetune": 0}
    start = initial_motion(noisy_scene.bundle, quick(), odometer=odometer).joints_world[:, 0]

    def drift(anchor: float) -> float:
        cfg = quick(iters=iters, use_prior=True, skip_finetune=True, guidance_root_anchor=anchor)
        pelvis = fit(noisy_scene.bundle, cfg, prior, odometer=odometer).motion.joints_world[:, 0]
        return float(np.linalg.norm(pelvis - start, axis=-1).mean())

    anchored, free = drift(1.0), drift(0.0)
    assert anchored < 0.5 * free, (anchored, free)


def test_the_fit_leaves_the_callers_threads_and_random_generator_alone(noisy_scene):
    import torch

    before_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(123)
        state = torch.get_rng_state()
        iters = {"warmup": 3, "guidance": 3, "finetune": 3}
        a = fit(noisy_scene.bundle, quick(iters=iters)).motion
        assert torch.get_num_threads() == 1 and torch.equal(torch.get_rng_state(), state)
        assert not torch.are_deterministic_algorithms_enabled()
        torch.manual_seed(456)  # another caller state: the fit's own draws still follow its seed
        b = fit(noisy_scene.bundle, quick(iters=iters)).motion
        np.testing.assert_array_equal(a.joints_world, b.joints_world)
    finally:
        torch.set_num_threads(before_threads)


@pytest.mark.slow
def test_output_world_is_gravity_aligned_with_origin_on_the_floor(noisy_scene):
    m = fit(noisy_scene.bundle, quick()).motion
    from diffopt_core.body.canonical import JOINT_INDEX as J

    torso = m.joints_world[:, J["spine3"]] - m.joints_world[:, J["pelvis"]]
    up = torso.mean(0) / np.linalg.norm(torso.mean(0))
    assert up[1] > 0.965  # within ~15 degrees of +Y (the truth: 6.6; the regressor bias tilts the torso, not the world)
    np.testing.assert_allclose(m.root_trans[0, [0, 2]], 0.0, atol=1e-9)
    pelvis_height = m.root_trans[:, 1].mean()
    assert 0.7 < pelvis_height < 1.2


@pytest.mark.slow
def test_cli_fit_writes_motion_and_report(tmp_path, noisy_scene):
    bundle_path = tmp_path / "walk.npz"
    save_bundle(noisy_scene.bundle, bundle_path)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"preset": "fast", "iters": {"warmup": 4, "guidance": 2, "finetune": 2}}))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "diffopt_core.cli", "fit", str(bundle_path), "--out", str(out),
                           "--config", str(cfg), "--no-prior", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "fitted 60 frames" in proc.stdout and "prior OFF" in proc.stdout
    m = load_motion(out / "motion.npz")
    assert m.num_frames == 60 and m.local_rotmats.shape == (60, 22, 3, 3)
    report = json.loads((out / "report.json").read_text())
    assert [s["stage"] for s in report["fit"]["stages"]] == ["warmup", "guidance", "finetune"]
    permissive = subprocess.run([sys.executable, "-m", "diffopt_core.cli", "fit", str(bundle_path), "--out",
                                 str(tmp_path / "cmu"), "--config", str(cfg), "--prior", "cmu", "--quiet"],
                                capture_output=True, text=True)
    assert permissive.returncode == 0, permissive.stderr
    assert "prior ON (diffopt-mdm-pos137-cmu)" in permissive.stdout
    report = json.loads((tmp_path / "cmu" / "report.json").read_text())
    assert report["config"]["options"]["prior"] == "cmu" and report["fit"]["odometer"] == "diffopt-odometer-cmu"


@pytest.mark.slow
def test_cli_rejects_a_bad_bundle_with_one_line(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, fps=np.float64(-1))
    proc = subprocess.run([sys.executable, "-m", "diffopt_core.cli", "fit", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.npz" in lines[0] and "missing key 'keypoints'" in lines[0]
    assert not (tmp_path / "o" / "motion.npz").exists()


def test_nan_on_undetected_keypoints_does_not_leak(noisy_scene):
    import dataclasses

    kp = noisy_scene.bundle.keypoints.copy()
    kp[::7, 3, :2] = np.nan
    kp[::7, 3, 2] = 0.0
    bundle = dataclasses.replace(noisy_scene.bundle, keypoints=kp)  # built directly, not validated
    result = fit(bundle, quick(iters={"warmup": 3, "guidance": 3, "finetune": 3}))
    assert np.isfinite(result.motion.joints_world).all() and np.isfinite(result.report["reprojection_px"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slam_scale_is_recovered_under_regressor_noise(seed):
    """The start recovers the SLAM camera's unknown translation scale from the planted feet on emdb-like inputs
    of a real 100-frame walk (Bandai set 1, not a benchmark clip) to within 12 %; the earlier absolute-speed
    estimator came out 19-22 % short here, and a scale that far off doubles the init's G-MPJPE."""
    from diffopt_core.body.model import load_body
    from diffopt_core.fit.start import prepare_start

    walk = load_mocap_clip(SHARED / "mocap" / "bandai" / "dataset-1" / "dataset-1_walk_active_001.bvh.gz")
    scene = make_scenario(walk, scenario_preset("emdb-like"), seed=seed, num_frames=100)
    estimate = prepare_start(scene.bundle, load_body()).slam_scale
    assert estimate * scene.camera.slam_scale == pytest.approx(1.0, abs=0.12)

"""The shipped prior: it loads, denoises a real held-out clip better than the same network untrained, and as an
SDS regulariser it brings a corrupted held-out clip closer to the clean one. The clip is read from the shared
mocap folder with the project's reader, so nothing from `runs/` is needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from diffopt_core.mocap.resample import resample_linear
from diffopt_core.mocap.retarget import load_clip
from diffopt_core.prior import DiffusionPrior, SDSConfig, load_default_prior
from diffopt_core.prior.denoiser import Denoiser
from diffopt_core.prior.features import joints_to_features
from diffopt_core.prior.regularise import CorruptionConfig, RegulariseConfig, corrupt, errors_mm, regularise
from diffopt_core.prior.sds import DEFAULT_CHECKPOINT
from diffopt_core.prior.train import validation_errors, validation_loss

CLIP = "bandai/dataset-2/dataset-2_walk_active_003.bvh.gz"


@pytest.fixture(scope="module")
def prior() -> DiffusionPrior:
    p = load_default_prior()
    assert p is not None, f"the shipped checkpoint {DEFAULT_CHECKPOINT} is missing"
    return p


@pytest.fixture(scope="module")
def clip(prior: DiffusionPrior, shared_data: Path) -> torch.Tensor:
    assert CLIP in prior.model.held_out, "the test clip must be one the prior never saw"
    c = load_clip(shared_data / "mocap" / CLIP)
    return torch.from_numpy(resample_linear(c.joints, c.fps, 20.0).astype(np.float32))


def test_shipped_checkpoint_is_small_and_documented(prior: DiffusionPrior) -> None:
    assert DEFAULT_CHECKPOINT.stat().st_size < 30 * 2**20
    meta = prior.model.meta
    assert meta["steps"] > 0 and meta["final"] and meta["command"].startswith("diffopt prior train")
    assert len(prior.model.held_out) == meta["held_out_clips"] > 10
    assert (DEFAULT_CHECKPOINT.parent.parent / "MODEL_CARD.md").is_file()


def test_the_permissive_models_learned_nothing_from_bandai(shared_data: Path) -> None:
    """`--prior cmu`: the prior and the odometer trained on CMU data alone, so that their output is free of the
    Bandai-Namco data's non-commercial licence; both are small, say what they are, and run."""
    import diffopt_core.jobspec as jobspec
    from diffopt_core.odometer import load_named_odometer
    from diffopt_core.odometer.evaluate import contact_f1
    from diffopt_core.odometer.features import targets
    from diffopt_core.prior import load_named_prior

    assert "cmu" in jobspec.installed_priors()
    prior, odometer = load_named_prior("cmu"), load_named_odometer("cmu")
    meta = prior.model.meta
    assert meta["groups"] == ["cmu"] and all(lic.startswith("CMU") for lic in meta["licences"])
    assert meta["final"] and "--groups cmu" in meta["command"] and prior.name == "diffopt-mdm-pos137-cmu"
    assert odometer.meta["groups"] == ["cmu"] and odometer.name == "diffopt-odometer-cmu"
    for path in (jobspec.prior_path("cmu"), jobspec.odometer_path("cmu")):
        assert path.stat().st_size < 10 * 2**20
    assert prior.model.held_out and all(n.startswith("cmu/") for n in prior.model.held_out)
    from diffopt_core.eval.clips import load_mocap_clip
    from diffopt_core.eval.ground_truth import build_ground_truth

    held = "cmu/iclone_bvh/006_11.bvh"
    assert held in prior.model.held_out and held in odometer.meta["held_out"]
    walk = build_ground_truth(load_mocap_clip(shared_data / "mocap" / held), 30.0)
    joints = torch.as_tensor(walk.joints_world, dtype=torch.float32)
    out = odometer.predict(joints, 30.0)
    truth = targets(joints, 30.0).numpy()
    assert contact_f1(out.contact.numpy(), truth[:, :4]) > 0.85


def test_a_prior_is_chosen_by_name_and_an_uninstalled_one_is_refused_by_name(tmp_path: Path) -> None:
    from unittest import mock

    import diffopt_core.jobspec as jobspec
    from diffopt_core.errors import ConfigError
    from diffopt_core.prior import load_named_prior

    assert "bandai-cmu" in jobspec.installed_priors()
    assert load_named_prior("bandai-cmu").model.meta["groups"] == ["bandai", "cmu"]
    with pytest.raises(ConfigError, match="unknown prior 'humanml3d'"):
        load_named_prior("humanml3d")
    with mock.patch.object(jobspec, "PRIOR_DIR", tmp_path):  # nothing installed
        assert jobspec.installed_priors() == ()
        assert load_named_prior("bandai-cmu") is None  # the default may be absent: the fit runs without it, saying so
        with pytest.raises(ConfigError, match="prior 'cmu' is not installed"):
            load_named_prior("cmu")


def test_trained_denoiser_beats_untrained_on_a_held_out_clip(prior: DiffusionPrior, clip: torch.Tensor) -> None:
    m = prior.model
    x = m.normalise(joints_to_features(clip))
    W = int(m.meta["window"])
    windows = torch.stack([x[s:s + W] for s in range(0, x.shape[0] - W + 1, W // 4)])
    torch.manual_seed(0)
    untrained = Denoiser(m.denoiser.config).eval()
    ts = (100, 300, 600)
    trained_loss = validation_loss(m.denoiser, m.diffusion, windows, ts)
    untrained_loss = validation_loss(untrained, m.diffusion, windows, ts)
    for t in ts:
        assert trained_loss[t] < 0.5 * untrained_loss[t], (t, trained_loss, untrained_loss)


def test_sds_brings_a_corrupted_held_out_clip_closer_to_the_clean_one(prior: DiffusionPrior,
                                                                      clip: torch.Tensor) -> None:
    clean = clip[:100]
    g = torch.Generator().manual_seed(0)
    bad = corrupt(clean, CorruptionConfig(joint_noise=0.03, jitter=0.02, drift=0.0), g)
    fixed = regularise(bad, prior.with_config(SDSConfig(windows_per_step=1)), 20.0, RegulariseConfig(iters=30), g)
    before, after = errors_mm(bad, clean), errors_mm(fixed, clean)
    assert after["mpjpe_mm"] < 0.75 * before["mpjpe_mm"], (before, after)
    assert after["accel_mm"] < 0.5 * before["accel_mm"], (before, after)


def test_sample_command_writes_motions_longer_than_the_window(tmp_path: Path) -> None:
    from diffopt_core.prior.cli import main
    out = tmp_path / "s.npz"
    assert main(["sample", "--frames", "80", "--num", "2", "--ddim-steps", "4", "--out", str(out),
                 "--threads", "1"]) == 0
    z = np.load(out)
    assert z["joints"].shape == (2, 80, 22, 3) and float(z["fps"]) == 20.0
    assert np.isfinite(z["joints"]).all()
    pelvis = z["joints"][:, :, 0, 1]
    assert 0.3 < float(np.median(pelvis)) < 1.5  # the pelvis stays at a human height



@pytest.mark.parametrize(("base", "feet", "clip_name"), [
    ("prior.pt", "prior_feet.pt", CLIP),
    ("prior_cmu.pt", "prior_cmu_feet.pt", "cmu/iclone_bvh/006_11.bvh"),
])
def test_the_feet_priors_keep_planted_feet_planted_better_than_their_base(base: str, feet: str, clip_name: str,
                                                                          shared_data: Path) -> None:
    """`prior_feet.pt` / `prior_cmu_feet.pt`, each prior fine-tuned with the foot-step term (MODEL_CARD, "Foot
    steps"): on a real held-out clip their denoised planted feet slide far less than their base's, and they still
    denoise."""
    from diffopt_core.prior.checkpoint import load_checkpoint
    models = {name: load_checkpoint(DEFAULT_CHECKPOINT.parent / name) for name in (base, feet)}
    assert models[feet].meta["init"]["steps"] == models[base].meta["steps"]
    assert models[feet].held_out == models[base].held_out and clip_name in models[feet].held_out
    assert models[feet].meta["groups"] == models[base].meta["groups"]
    c = load_clip(shared_data / "mocap" / clip_name)
    joints = torch.from_numpy(resample_linear(c.joints, c.fps, 20.0).astype(np.float32))
    ts = (300, 600)
    errors = {}
    for name, m in models.items():
        x = m.normalise(joints_to_features(joints))
        W = int(m.meta["window"])
        windows = torch.stack([x[s:s + W] for s in range(0, x.shape[0] - W + 1, W // 4)])
        mse, errors[name] = validation_errors(m.denoiser, m.diffusion, windows, ts, (m.mean, m.std))
        assert max(mse.values()) < 0.3
    for t in ts:
        assert errors[feet][t] < 0.6 * errors[base][t], errors

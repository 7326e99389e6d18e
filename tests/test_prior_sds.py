"""SDS loss: its gradient is w(t) (x - x0_hat) through the feature map, windows, repeatability, bad input."""

from __future__ import annotations

import pytest
import torch

from diffopt_core.errors import ConfigError
from diffopt_core.prior.checkpoint import PriorModel
from diffopt_core.prior.denoiser import Denoiser, DenoiserConfig
from diffopt_core.prior.interface import MotionPrior
from diffopt_core.prior.sds import FEATURE_BLOCKS, DiffusionPrior, SDSConfig, feature_mask
from diffopt_core.prior.synthetic import walking_motion


def _toy_prior(config: SDSConfig) -> DiffusionPrior:
    torch.manual_seed(0)
    den = Denoiser(DenoiserConfig(width=32, layers=1, heads=2, max_frames=64)).eval()
    for p in den.parameters():
        p.requires_grad_(False)
    return DiffusionPrior(PriorModel(den, torch.zeros(137), torch.full((137,), 0.5)), config)


def test_it_is_a_motion_prior() -> None:
    prior = _toy_prior(SDSConfig())
    assert isinstance(prior.name, str) and prior.name
    assert callable(getattr(prior, "sds_loss"))
    p: MotionPrior = prior  # the Protocol the fit uses
    assert p is prior


def test_gradient_in_feature_space_is_w_times_x_minus_x0hat() -> None:
    cfg = SDSConfig(t_min=200, t_max=200, window=30, windows_per_step=1, weighting="sigma")
    prior = _toy_prior(cfg)
    j = walking_motion(40).requires_grad_(True)
    x = prior.normalised_features(j, 20.0).detach().requires_grad_(True)
    g = torch.Generator().manual_seed(5)
    # replay the loss's draws to get its x0_hat
    start = torch.randint(0, x.shape[0] - 30 + 1, (1,), generator=g)
    t = torch.randint(200, 201, (1,), generator=g)
    noise = torch.randn((1, 30, 137), generator=g)
    win = x[start.item():start.item() + 30][None]
    d = prior.model.diffusion
    x0_hat = prior.model.denoiser(d.q_sample(win.detach(), t, noise), t)
    w = float(d.s[200])
    expected = torch.zeros_like(x)
    expected[start.item():start.item() + 30] = (w * (win - x0_hat) / win.numel())[0].detach()
    loss = prior.sds_loss(j, 20.0, torch.Generator().manual_seed(5))
    (gj,) = torch.autograd.grad(loss, j)
    # the same gradient, pulled back through the features by autograd
    (ref,) = torch.autograd.grad(prior.normalised_features(j, 20.0), j, grad_outputs=expected)
    torch.testing.assert_close(gj, ref, atol=1e-6, rtol=1e-4)
    assert gj.abs().sum() > 0


def test_same_generator_seed_gives_the_same_loss_and_windows_cover_long_motions() -> None:
    prior = _toy_prior(SDSConfig(window=32, windows_per_step=3))
    j = walking_motion(300, fps=30.0).requires_grad_(True)
    a = prior.sds_loss(j, 30.0, torch.Generator().manual_seed(1))
    b = prior.sds_loss(j, 30.0, torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    touched = torch.zeros(300, dtype=torch.bool)
    g = torch.Generator().manual_seed(2)
    for _ in range(30):
        (gj,) = torch.autograd.grad(prior.sds_loss(j, 30.0, g), j)
        touched |= gj.abs().sum((1, 2)) > 0
    assert touched.float().mean() > 0.9  # random windows reach the whole motion


def test_the_annealed_schedule_moves_its_band_from_high_to_low_t_and_the_fit_drives_it() -> None:
    prior = _toy_prior(SDSConfig(t_min=200, t_max=900, schedule="anneal", anneal_band=100))
    assert prior.timestep_range(0.0) == (850, 900)
    assert prior.timestep_range(0.5) == (500, 600)
    assert prior.timestep_range(1.0) == (200, 250)
    assert prior.timestep_range(None) == (200, 900)  # no progress known: the whole range
    assert _toy_prior(SDSConfig(t_min=200, t_max=900)).timestep_range(0.0) == (200, 900)  # uniform ignores it

    from diffopt_core.fit.optimize import _Runner

    class Problem:
        sds_progress = None

    seen: list[tuple[str, float | None]] = []
    p = Problem()
    runner = _Runner(p, 3 + 2 * 4 + 4, None, None, sds_total=8)
    runner.run("warmup", 3, lambda: seen.append(("warmup", p.sds_progress)) or {})
    runner.run("guidance", 4, lambda: seen.append(("guidance", p.sds_progress)) or {})
    runner.run("finetune", 4, lambda: seen.append(("finetune", p.sds_progress)) or {})
    progress = [f for stage, f in seen if stage != "warmup"]
    assert [f for stage, f in seen if stage == "warmup"] == [None, None, None]
    assert progress[0] == 0.0 and progress[-1] == 1.0 and progress == sorted(progress)


def test_short_motion_uses_all_frames_and_too_short_is_refused() -> None:
    prior = _toy_prior(SDSConfig(window=64))
    j = walking_motion(12).requires_grad_(True)
    (gj,) = torch.autograd.grad(prior.sds_loss(j, 20.0, torch.Generator().manual_seed(0)), j)
    assert (gj.abs().sum((1, 2)) > 0).all()
    with pytest.raises(ConfigError, match="too short"):
        prior.sds_loss(walking_motion(2), 20.0, torch.Generator())


def test_feature_blocks_split_the_loss_without_overlap() -> None:
    masks = torch.stack([feature_mask((name,)) for name in FEATURE_BLOCKS])
    assert (masks.sum(0) == 1).all()  # every one of the 137 features in exactly one block
    j = walking_motion(60)
    whole = _toy_prior(SDSConfig()).sds_loss(j, 20.0, torch.Generator().manual_seed(3))
    parts = [_toy_prior(SDSConfig(blocks=(name,))).sds_loss(j, 20.0, torch.Generator().manual_seed(3))
             for name in FEATURE_BLOCKS]
    torch.testing.assert_close(sum(parts), whole)
    assert all(p > 0 for p in parts)
    with pytest.raises(ConfigError, match="blocks"):
        SDSConfig(blocks=("root", "hands"))


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="t_min"):
        SDSConfig(t_min=500, t_max=100)
    with pytest.raises(ConfigError, match="weighting"):
        SDSConfig(weighting="snr")

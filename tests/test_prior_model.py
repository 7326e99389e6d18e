"""Denoiser, diffusion schedule, data split, window sampling, checkpoints, and a tiny training run."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.prior.checkpoint import load_checkpoint, save_checkpoint
from diffopt_core.prior.dataset import Clip, WindowSampler, is_held_out, load_clips, split_clips
from diffopt_core.prior.denoiser import Denoiser, DenoiserConfig
from diffopt_core.prior.diffusion import Diffusion, cosine_alpha_bar
from diffopt_core.prior.synthetic import walking_motion
from diffopt_core.prior.train import TrainConfig, foot_step_loss, train

TINY = DenoiserConfig(width=32, layers=1, heads=2, max_frames=64)


def _archive(path: Path, n: int = 24) -> Path:
    rng = np.random.default_rng(0)
    js = [walking_motion(int(rng.integers(50, 120)), speed=float(rng.uniform(0.6, 1.8)),
                         turn_rate=float(rng.uniform(-0.5, 0.5)), yaw0=float(rng.uniform(-3, 3))).numpy()
          for _ in range(n)]
    off = np.concatenate([[0], np.cumsum([len(j) for j in js])]).astype(np.int64)
    np.savez(path, joints=np.concatenate(js), clip_offsets=off, clip_names=np.array([f"syn/{i}" for i in range(n)]),
             clip_groups=np.array(["cmu" if i % 2 else "bandai" for i in range(n)]),
             clip_licences=np.array(["synthetic"] * n), fps=np.float64(20.0))
    return path


def test_denoiser_shapes_and_window_limit() -> None:
    m = Denoiser(TINY)
    x = torch.randn(3, 40, 137)
    assert m(x, torch.tensor([0, 500, 999])).shape == (3, 40, 137)
    with pytest.raises(ConfigError, match="max_frames=64"):
        m(torch.randn(1, 65, 137), torch.tensor([1]))


def test_cosine_schedule_runs_from_clean_to_noise() -> None:
    ab = cosine_alpha_bar()
    assert ab.shape == (1000,)
    assert (ab[1:] < ab[:-1]).all()
    assert ab[0] > 0.999 and ab[-1] < 1e-6
    d = Diffusion()
    torch.testing.assert_close(d.a ** 2 + d.s ** 2, torch.ones(1000))


def test_ddim_with_an_oracle_recovers_x0() -> None:
    d = Diffusion()
    x0 = torch.randn(2, 10, 137)
    x_t = d.q_sample(x0, torch.tensor([700, 300]), torch.randn_like(x0))
    calls = []

    def oracle(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        calls.append(t.clone())
        return x0
    torch.testing.assert_close(d.ddim_x0(oracle, x_t, torch.tensor([700, 300]), 4), x0)
    assert len(calls) == 4 and calls[-1].tolist() == [0, 0]


def test_split_is_by_clip_deterministic_and_disjoint() -> None:
    clips = [Clip(f"bandai/clip_{i}.bvh", "bandai", "", np.zeros((30, 22, 3), np.float32)) for i in range(400)]
    train_c, held = split_clips(clips, 0.05)
    assert {c.name for c in train_c}.isdisjoint({c.name for c in held})
    assert 5 <= len(held) <= 40
    assert [c.name for c in held] == [c.name for c in clips if is_held_out(c.name, 0.05)]
    with pytest.raises(ConfigError, match="val_fraction"):
        split_clips(clips, 0.7)


def test_windows_never_straddle_two_clips() -> None:
    feats = [np.full((n, 137), float(i), np.float32) for i, n in enumerate((20, 5, 50))]
    s = WindowSampler(feats, np.zeros(137, np.float32), np.ones(137, np.float32))
    w = s.sample(np.random.default_rng(0), 200, 10)
    assert w.shape == (200, 10, 137)
    assert (w[:, :, 0] == w[:, :1, 0]).all()  # one clip per window
    assert set(w[:, 0, 0].tolist()) == {0.0, 2.0}  # the 5-frame clip cannot hold a 10-frame window
    with pytest.raises(ConfigError, match="no clip has 60 frames"):
        s.sample(np.random.default_rng(0), 1, 60)


def test_training_windows_reach_every_clip_however_short() -> None:
    """Clips shorter than the training window are drawn as often as their share of the frames."""
    lengths = (200, 45, 300, 40, 60)
    feats = [np.full((n, 137), float(i), np.float32) for i, n in enumerate(lengths)]
    s = WindowSampler(feats, np.zeros(137, np.float32), np.ones(137, np.float32))
    rng, seen = np.random.default_rng(0), np.zeros(len(lengths))
    for _ in range(200):
        groups = s.sample_groups(rng, 32, 64)
        assert sum(len(g) for g in groups) == 32
        for g in groups:
            assert (g[:, :, 0] == g[:, :1, 0]).all()  # one clip per window
            assert g.shape[1] == 64 or g.shape[1] <= 60
            np.add.at(seen, g[:, 0, 0].numpy().astype(int), 1)
    share = np.array(lengths) / sum(lengths)
    np.testing.assert_allclose(seen / seen.sum(), share, atol=0.02)


def test_checkpoint_round_trip_and_bad_files(tmp_path: Path) -> None:
    m = Denoiser(TINY)
    save_checkpoint(tmp_path / "p.pt", m, torch.zeros(137), torch.ones(137), ["a", "b"], {"steps": 3}, half=True)
    loaded = load_checkpoint(tmp_path / "p.pt")
    assert loaded.held_out == ["a", "b"] and loaded.meta["steps"] == 3
    x, t = torch.randn(1, 8, 137), torch.tensor([100])
    torch.testing.assert_close(loaded.denoiser(x, t), m.eval()(x, t), atol=2e-2, rtol=2e-2)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(FormatError, match="bad.pt"):
        load_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(FormatError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


def test_archive_errors(tmp_path: Path) -> None:
    np.savez(tmp_path / "x.npz", joints=np.zeros((3, 22, 3)))
    with pytest.raises(FormatError, match="lacks keys"):
        load_clips(tmp_path / "x.npz")
    with pytest.raises(ConfigError, match="unknown groups"):
        load_clips(_archive(tmp_path / "a.npz", 4), ("nope",))


@pytest.mark.slow
def test_training_reduces_held_out_loss_on_tiny_data(tmp_path: Path) -> None:
    data = _archive(tmp_path / "syn.npz")
    cfg = TrainConfig(steps=120, batch=8, window=32, warmup=10, lr=2e-3, eval_every=40, val_fraction=0.15,
                      val_windows=16, threads=1, seed=3, denoiser=TINY)
    meta = train(data, tmp_path / "out", cfg, progress=False)
    before, after = np.mean(list(meta["val_untrained"].values())), np.mean(list(meta["val_ema"].values()))
    assert after < 0.6 * before, (before, after)
    assert meta["steps"] == 120
    for name in ("prior.pt", "history.json", "loss_curve.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    held = load_checkpoint(tmp_path / "out" / "prior.pt").held_out
    assert held and all(is_held_out(n, 0.15) for n in held)


def test_a_resumed_run_continues_exactly_where_it_stopped(tmp_path: Path) -> None:
    """80 steps in one go, and 40 + 40 (the first leg stopped by `stop_after`, the second resumed from its
    state.pt), give the same weights: model, EMA, optimiser, data order and schedule all carry over."""
    data = _archive(tmp_path / "syn.npz")
    cfg = dict(steps=80, batch=8, window=32, warmup=10, lr=2e-3, eval_every=20, val_fraction=0.15, val_windows=16,
               threads=1, seed=3, denoiser=TINY)
    train(data, tmp_path / "whole", TrainConfig(**cfg), progress=False)
    first = train(data, tmp_path / "split", TrainConfig(stop_after=40, **cfg), progress=False)
    assert first["steps"] == 40 and not first["final"]
    meta = train(data, tmp_path / "split", TrainConfig(**cfg), progress=False, resume=tmp_path / "split" / "state.pt")
    assert meta["steps"] == 80 and meta["final"] and [r["from_step"] for r in meta["runs"]] == [0, 40]
    history = json.loads((tmp_path / "split" / "history.json").read_text())["history"]
    assert [h["step"] for h in history] == [20, 40, 60, 80]
    whole, split = (load_checkpoint(tmp_path / d / "prior.pt").denoiser.state_dict() for d in ("whole", "split"))
    assert all(torch.equal(whole[k], split[k]) for k in whole)
    with pytest.raises(ConfigError, match="already has 80 steps"):
        train(data, tmp_path / "split", TrainConfig(**cfg), progress=False, resume=tmp_path / "split" / "state.pt")


def test_foot_step_loss_is_zero_on_the_data_and_counts_only_planted_feet() -> None:
    j = walking_motion(40, dtype=torch.float64)
    from diffopt_core.prior.features import SL_CONTACT, SL_ROOT_VEL, joints_to_features
    f = joints_to_features(j)[None]
    mean, std = torch.zeros(137, dtype=torch.float64), torch.ones(137, dtype=torch.float64)
    assert float(foot_step_loss(f, f, mean, std)) == 0.0
    drift = f.clone()
    drift[..., SL_ROOT_VEL] += 0.01
    assert float(foot_step_loss(drift, f, mean, std)) == pytest.approx(2.0)  # (0.01^2 + 0.01^2) / 0.01^2
    airborne = f.clone()
    airborne[..., SL_CONTACT] = 0.0
    assert float(foot_step_loss(drift, airborne, mean, std)) == 0.0
    assert float(foot_step_loss(drift, airborne, mean, std, planted_only=False)) == pytest.approx(2.0)


def test_a_fine_tune_starts_from_a_checkpoint_and_refuses_another_size(tmp_path: Path) -> None:
    data = _archive(tmp_path / "syn.npz")
    cfg = dict(batch=8, window=32, warmup=5, lr=2e-3, eval_every=10, val_fraction=0.15, val_windows=16, threads=1,
               seed=3, denoiser=TINY)
    base = train(data, tmp_path / "base", TrainConfig(steps=60, **cfg), progress=False)
    tuned = train(data, tmp_path / "tuned", TrainConfig(steps=20, foot_weight=0.01, **cfg), progress=False,
                  init=tmp_path / "base" / "prior.pt")
    assert tuned["init"]["steps"] == 60 and tuned["steps"] == 20
    history = json.loads((tmp_path / "tuned" / "history.json").read_text())["history"]
    assert all(h["train_foot"] > 0 for h in history)
    start = np.mean(list(base["val_ema"].values()))
    assert np.mean(list(tuned["init"]["val"].values())) == pytest.approx(start, rel=0.02)  # float16 weights
    assert np.mean(list(tuned["val_ema"].values())) < 1.5 * start  # it goes on from there, not from scratch
    assert np.mean(list(tuned["val_untrained"].values())) > 2 * start
    bigger = replace(TINY, width=48)
    with pytest.raises(ConfigError, match="has the network"):
        train(data, tmp_path / "x", TrainConfig(steps=5, **{**cfg, "denoiser": bigger}), progress=False,
              init=tmp_path / "base" / "prior.pt")
    with pytest.raises(ConfigError, match="either resume"):
        train(data, tmp_path / "x", TrainConfig(steps=5, **cfg), progress=False, init=tmp_path / "base" / "prior.pt",
              resume=tmp_path / "base" / "state.pt")


def test_sample_statistics_report_skating_among_travelling_motions_apart() -> None:
    """A set that stands still half the time halves its skating share; the share over travelling motions does not
    move with it."""
    from diffopt_core.prior.stats import summarise
    pose = walking_motion(2).numpy()[:1]
    still = np.repeat(pose, 40, axis=0)
    sliding = still + np.arange(40)[:, None, None] * np.array([0.05, 0.0, 0.0])  # 1 m/s at 20 fps, feet too
    both = summarise([still, sliding], fps=20.0)
    assert both["foot_skate_ratio"] == pytest.approx(0.5)
    assert both["moving_share"] == pytest.approx(0.5)
    assert both["foot_skate_ratio_moving"] == pytest.approx(1.0)
    assert both["pelvis_speed_m_s"] == pytest.approx(0.5)
    assert np.isnan(summarise([still], fps=20.0)["foot_skate_ratio_moving"])

"""Training loop of the motion prior: x0-MSE on random windows of normalised features, AdamW, EMA weights.

Runs accumulate: `out/state.pt` holds the whole run state (net, EMA, optimiser, step, wall time, data order, the
history) and is written with every checkpoint, so `train(..., resume=out/state.pt)` (`diffopt prior train
--resume`) continues where a run stopped, on the same or another device. The learning-rate schedule runs over the
new run's `steps` (or `minutes`, counted from the first run), so a continued run with a larger `steps` extends the
cosine instead of restarting it.

`train(..., init=prior.pt)` (`--init`) instead starts a new run from a checkpoint's weights, and `foot_weight`
adds the foot-step term (`foot_step_loss`) to the x0-MSE: that is how `checkpoints/prior_feet.pt` was made.

Data augmentation: every training clip also enters mirrored (left/right swapped, x -> -x). A random yaw would be
a no-op: the features are yaw-invariant by construction (tests/test_prior_features.py checks it).
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from diffopt_core.errors import ConfigError
from diffopt_core.prior.checkpoint import load_checkpoint, save_checkpoint
from diffopt_core.prior.dataset import (WindowSampler, clip_features, feature_stats, load_clips, split_clips)
from diffopt_core.prior.denoiser import Denoiser, DenoiserConfig, parameter_count
from diffopt_core.prior.diffusion import Diffusion
from diffopt_core.prior.features import SL_CONTACT, foot_steps
from diffopt_core.runtime import set_threads

VAL_T = (10, 100, 300, 500, 700, 900)
FOOT_STEP_SCALE = 0.01
"""Metres per frame at 20 fps (0.2 m/s, the samples' skating threshold) that count as one unit of foot-step error."""


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run."""

    steps: int = 100_000
    """Upper bound on optimiser steps."""
    minutes: float | None = None
    """Wall-clock limit; training stops at whichever of steps / minutes comes first."""
    stop_after: int | None = None
    """Steps to run in this invocation; the schedule still spans `steps` (continue with `resume`)."""
    batch: int = 32
    """Windows per batch."""
    window: int = 64
    """Window length in frames at 20 fps (the median clip is 99 frames; shorter clips form their own group)."""
    short_window_prob: float = 0.25
    """Fraction of batches that use a shorter random length in [16, window], so short motions are in-distribution."""
    lr: float = 4e-4
    """Peak AdamW learning rate (linear warm-up, then cosine decay towards 10% over `steps` or `minutes`)."""
    warmup: int = 300
    """Warm-up steps."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    ema_decay: float = 0.999
    """Exponential moving average of the weights (the EMA weights are the ones saved)."""
    seed: int = 0
    """Seeds initialisation, windows, timesteps and noise."""
    val_fraction: float = 0.05
    """Share of clips held out (by a hash of the clip name)."""
    val_windows: int = 64
    """Fixed held-out windows used for validation."""
    eval_every: int = 250
    """Validation / log period in steps."""
    checkpoint_minutes: float = 5.0
    """Write `out/prior.pt` at least this often."""
    snapshot_every: int | None = None
    """Also keep the EMA weights of every multiple of this many steps as `out/prior_stepN.pt`, for evaluation."""
    foot_weight: float = 0.0
    """Weight of the foot-step term (`foot_step_loss`) beside the x0-MSE; 0 trains on the x0-MSE alone."""
    foot_frames: Literal["planted", "all"] = "all"
    """Frames the foot-step term counts: every frame, or those the data has planted (weighted by its contacts;
    that biased the samples towards standing still, MODEL_CARD "Foot steps")."""
    threads: int = 1
    """torch intra-op threads."""
    device: str = "cpu"
    """torch device of the training step ("cuda" where one is available); checkpoints are always CPU tensors."""
    groups: tuple[str, ...] | None = None
    """Data groups to train on (e.g. ('cmu',)); None = all."""
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    """Network size."""


def foot_step_loss(x0_hat: torch.Tensor, x0: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
                   planted_only: bool = True) -> torch.Tensor:
    """Squared error of the decoded foot steps of `x0_hat` against those of the data `x0` (normalised features,
    (B, L, 137)), in units of FOOT_STEP_SCALE, weighted by the data's foot contacts (or on every frame).

    The x0-MSE weighs a foot's step only through its small share of the features, yet a planted foot decodes from
    the root velocity and the pelvis-relative positions together, and a small error in either makes it slide
    (MDM's foot-contact loss, taken here against the data's own steps instead of zero)."""
    pred, true = x0_hat * std + mean, x0 * std + mean
    err = (foot_steps(pred) - foot_steps(true)).pow(2).sum(-1) / FOOT_STEP_SCALE ** 2
    contact = true[..., :-1, SL_CONTACT].clamp(0.0, 1.0) if planted_only else torch.ones_like(err)
    return (contact * err).sum() / contact.sum().clamp_min(1.0)


def _lr_factor(progress: float, step: int, warmup: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    return 0.1 + 0.45 * (1 + math.cos(math.pi * min(progress, 1.0)))


def _load_init(model: Denoiser, path: str | Path, cfg: TrainConfig, mean: np.ndarray, std: np.ndarray) -> None:
    """Copy a checkpoint's weights into `model`, refusing one of another size or trained on other data."""
    start = load_checkpoint(path)
    if start.denoiser.config != cfg.denoiser:
        raise ConfigError(f"--init {path} has the network {start.denoiser.config}, this run {cfg.denoiser}")
    if not (np.allclose(start.mean.numpy(), mean, atol=1e-4) and np.allclose(start.std.numpy(), std, rtol=1e-3)):
        raise ConfigError(f"--init {path} was trained on other data: its feature statistics differ from this archive's")
    model.load_state_dict(start.denoiser.state_dict())


@torch.no_grad()
def validation_errors(model: Denoiser, diffusion: Diffusion, windows: torch.Tensor, ts: tuple[int, ...],
                      stats: tuple[torch.Tensor, torch.Tensor] | None = None,
                      seed: int = 1234) -> tuple[dict[int, float], dict[int, float]]:
    """Mean x0-MSE (normalised features) of `model` on fixed windows at each t, with fixed noise, and from the same
    denoised windows, given the feature `stats` (mean, std), the foot-step error (`foot_step_loss` on planted
    feet; empty without `stats`)."""
    was_training = model.training
    model.eval()
    g = torch.Generator().manual_seed(seed)
    noise = torch.randn(windows.shape, generator=g)
    mse, foot = {}, {}
    for t in ts:
        tb = torch.full((windows.shape[0],), t, dtype=torch.long)
        x0 = model(diffusion.q_sample(windows, tb, noise), tb)
        mse[t] = float((x0 - windows).pow(2).mean())
        if stats is not None:
            foot[t] = float(foot_step_loss(x0, windows, *stats))
    model.train(was_training)
    return mse, foot


def validation_loss(model: Denoiser, diffusion: Diffusion, windows: torch.Tensor, ts: tuple[int, ...],
                    seed: int = 1234) -> dict[int, float]:
    """Mean x0-MSE (normalised features) of `model` on fixed windows at each t, with fixed noise."""
    return validation_errors(model, diffusion, windows, ts, seed=seed)[0]


def _plot(history: list[dict[str, Any]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    steps = [h["step"] for h in history]
    ax.plot(steps, [h["train"] for h in history], label="train x0-MSE (mean of last period)")
    ax.plot(steps, [h["val_mean"] for h in history], label="held-out x0-MSE (EMA, mean over t)")
    ax.set_xlabel("step"); ax.set_ylabel("loss (normalised features)"); ax.set_yscale("log")
    ax.grid(alpha=0.3); ax.legend()
    fig.tight_layout(); fig.savefig(path, dpi=100); plt.close(fig)


def train(data: str | Path, out: str | Path, cfg: TrainConfig, command: str = "",
          progress: bool = True, resume: str | Path | None = None,
          init: str | Path | None = None) -> dict[str, Any]:
    """Train (or, with `resume`, continue) on the archive `data`, writing prior.pt, state.pt, history.json and
    loss_curve.png into `out`. `init` starts a new run (new optimiser and schedule) from the weights of a prior
    checkpoint trained on the same archive and size: a fine-tune."""
    if resume is not None and init is not None:
        raise ConfigError("give either resume (continue a run) or init (start a new run from a checkpoint)")
    if cfg.window > cfg.denoiser.max_frames or cfg.window < 16:
        raise ConfigError(f"window must be in [16, {cfg.denoiser.max_frames}], got {cfg.window}")
    set_threads(cfg.threads)  # a training run is its own batch job: its config owns the process
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    train_clips, held = split_clips(load_clips(data, cfg.groups), cfg.val_fraction)
    tr_feats = clip_features(train_clips, mirror=True)
    mean, std = feature_stats(tr_feats)
    sampler = WindowSampler(tr_feats, mean, std)
    val_sampler = WindowSampler(clip_features(held, mirror=False), mean, std)
    dev = torch.device(cfg.device)
    val_windows = val_sampler.sample(np.random.default_rng(999), cfg.val_windows, cfg.window).to(dev)
    model = Denoiser(cfg.denoiser).to(dev)
    ema = copy.deepcopy(model).eval()
    for p in ema.parameters():
        p.requires_grad_(False)
    diffusion = Diffusion()
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    val_untrained = validation_loss(model, diffusion, val_windows, VAL_T)
    meta: dict[str, Any] = {
        "command": command, "config": json.loads(json.dumps(asdict(cfg), default=list)),
        "params": parameter_count(model), "train_clips": len(train_clips), "held_out_clips": len(held),
        "train_frames": int(sum(len(c.joints) for c in train_clips)), "groups": sorted({c.group for c in train_clips}),
        "licences": sorted({c.licence for c in train_clips}), "val_untrained": val_untrained, "window": cfg.window,
        "threads": cfg.threads, "seed": cfg.seed, "runs": [],
    }
    if init is not None:
        _load_init(model, init, cfg, mean, std)
        ema.load_state_dict(model.state_dict())
        meta["init"] = {"checkpoint": str(init), "steps": load_checkpoint(init).meta.get("steps"),
                        "val": validation_loss(model, diffusion, val_windows, VAL_T)}
    mean_t, std_t = torch.from_numpy(mean).to(dev), torch.from_numpy(std).to(dev)
    held_names = [c.name for c in held]
    history: list[dict[str, Any]] = []
    step, elapsed_before = 0, 0.0
    if resume is not None:
        state = torch.load(resume, map_location=dev, weights_only=False)  # our own run state
        model.load_state_dict(state["model"])
        ema.load_state_dict(state["ema"])
        opt.load_state_dict(state["opt"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"].cpu())
        step, elapsed_before, history = state["step"], state["elapsed"], state["history"]
        meta["val_untrained"], meta["runs"] = state["val_untrained"], state["runs"]
        if state.get("init"):
            meta["init"] = state["init"]
        if step >= cfg.steps:
            raise ConfigError(f"the run in {resume} already has {step} steps; ask for more than that (--steps)")
    meta["runs"] = meta["runs"] + [{"from_step": step, "command": command, "device": cfg.device}]
    t0 = time.monotonic()
    last_ckpt, running, running_foot = t0, [], []
    bar = tqdm(total=cfg.steps, initial=step, disable=not progress, desc="prior train", mininterval=5.0)

    def wall() -> float:
        return elapsed_before + time.monotonic() - t0

    def save_weights(name: str, final: bool) -> None:
        meta.update(steps=step, wall_s=round(wall(), 1), final=final,
                    val_ema=validation_loss(ema, diffusion, val_windows, VAL_T))
        save_checkpoint(out / name, ema, torch.from_numpy(mean), torch.from_numpy(std), held_names, meta,
                        half=True)

    def save(final: bool) -> None:
        save_weights("prior.pt", final)
        torch.save({"model": model.state_dict(), "ema": ema.state_dict(), "opt": opt.state_dict(),
                    "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "step": step, "elapsed": wall(), "history": history,
                    "val_untrained": meta["val_untrained"], "runs": meta["runs"], "init": meta.get("init")},
                   out / "state.tmp")
        (out / "state.tmp").replace(out / "state.pt")
        (out / "history.json").write_text(json.dumps({"meta": meta, "history": history}, indent=1))
        if history:
            _plot(history, out / "loss_curve.png")

    model.train()
    stop = cfg.steps if cfg.stop_after is None else min(cfg.steps, step + cfg.stop_after)
    while step < stop:
        elapsed_min = wall() / 60
        if cfg.minutes is not None and elapsed_min >= cfg.minutes:
            break
        frac = step / cfg.steps if cfg.minutes is None else max(step / cfg.steps, elapsed_min / cfg.minutes)
        for gparam in opt.param_groups:
            gparam["lr"] = cfg.lr * _lr_factor(frac, step, cfg.warmup)
        length = cfg.window
        if rng.random() < cfg.short_window_prob:
            length = int(rng.integers(16, cfg.window + 1))
        loss = torch.zeros((), device=dev)
        foot = torch.zeros((), device=dev)
        for x0 in sampler.sample_groups(rng, cfg.batch, length):  # each group weighted by its windows
            t = torch.from_numpy(rng.integers(0, diffusion.num_steps, size=len(x0))).to(dev)
            noise = torch.from_numpy(rng.standard_normal(x0.shape).astype(np.float32)).to(dev)
            x0 = x0.to(dev)
            x0_hat = model(diffusion.q_sample(x0, t, noise), t)
            loss = loss + len(x0) / cfg.batch * (x0_hat - x0).pow(2).mean()
            if cfg.foot_weight:
                foot = foot + len(x0) / cfg.batch * foot_step_loss(x0_hat, x0, mean_t, std_t,
                                                                      cfg.foot_frames == "planted")
        running.append(float(loss.detach()))
        running_foot.append(float(foot.detach()))
        loss = loss + cfg.foot_weight * foot
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        with torch.no_grad():
            d = min(cfg.ema_decay, (1 + step) / (10 + step))
            for pe, pm in zip(ema.parameters(), model.parameters()):
                pe.mul_(d).add_(pm.detach(), alpha=1 - d)
        step += 1
        bar.update(1)
        if step % cfg.eval_every == 0:
            val = validation_loss(ema, diffusion, val_windows, VAL_T)
            history.append({"step": step, "minutes": round(wall() / 60, 2),
                            "train": float(np.mean(running)), "train_foot": float(np.mean(running_foot)),
                            "val": val, "val_mean": float(np.mean(list(val.values())))})
            bar.set_postfix(train=f"{history[-1]['train']:.3f}", val=f"{history[-1]['val_mean']:.3f}")
            running, running_foot = [], []
        if cfg.snapshot_every and step % cfg.snapshot_every == 0 and step < cfg.steps:
            save_weights(f"prior_step{step}.pt", final=False)
        if time.monotonic() - last_ckpt > cfg.checkpoint_minutes * 60:
            save(final=False)
            last_ckpt = time.monotonic()
    bar.close()
    save(final=step >= cfg.steps)
    return meta

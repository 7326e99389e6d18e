"""Training the odometer: AdamW on random windows of the clean and corrupted training clips, resumable.

The arrays (`data.build_arrays`) are computed once per (archive, seed) and cached as one compact .npz beside the
run, which is also the file to carry to a GPU machine. Every `eval_every` steps the held-out loss is logged and
the whole run state (net, optimiser, step, data order) is saved, so `--resume` continues where a run stopped.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from diffopt_core.odometer.data import NOISE_PRESETS, Arrays, build_arrays, sample_windows
from diffopt_core.odometer.features import SL_CONTACT
from diffopt_core.odometer.model import BodyOdometer, OdometerConfig, OdometerNet, save_odometer
from diffopt_core.prior.dataset import load_clips, split_clips
from diffopt_core.runtime import set_threads

VAL_FRACTION = 0.05
"""The prior's by-clip split (`prior.dataset.is_held_out`), so neither model saw the benchmark's clips."""


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 3000
    minutes: float | None = None
    """Stop after this wall time even if `steps` are not done."""
    batch: int = 32
    window: int = 96
    lr: float = 1e-3
    weight_decay: float = 1e-4
    width: int = 128
    blocks: int = 4
    seed: int = 0
    eval_every: int = 250
    device: str = "cpu"
    threads: int = 2
    scale_range: tuple[float, float] = (0.8, 1.25)
    """Each training window is scaled by a factor drawn log-uniformly from this range (inputs, velocities and
    height alike): people differ in size, and the fit's body (1.82 m tall by default) is taller than most actors."""


def _data(archive: Path, out: Path, seed: int) -> tuple[Arrays, Arrays, list[str]]:
    cache = out / "data.npz"
    if cache.is_file():
        z = np.load(cache)
        parts = [Arrays(z[f"{p}_inputs"], z[f"{p}_targets"], z[f"{p}_lengths"]) for p in ("train", "val")]
        return parts[0], parts[1], [str(n) for n in z["held_out"]]
    train_clips, held = split_clips(load_clips(archive), VAL_FRACTION)
    train = build_arrays(train_clips, (None, *NOISE_PRESETS), mirror=True, seed=seed)
    val = build_arrays(held, ("emdb-like",), mirror=False, seed=seed + 1)
    out.mkdir(parents=True, exist_ok=True)
    np.savez(cache, train_inputs=train.inputs, train_targets=train.targets, train_lengths=train.lengths,
             val_inputs=val.inputs, val_targets=val.targets, val_lengths=val.lengths,
             held_out=np.array([c.name for c in held]))
    return train, val, [c.name for c in held]


def scale_augment(x: Tensor, y: Tensor, rng: np.random.Generator, scale_range: tuple[float, float]) -> tuple[Tensor, Tensor]:
    """The same windows as if every body were k times larger: inputs are linear in the joints, and so are the
    velocity and height targets; contacts and yaw rate do not change."""
    lo, hi = np.log(scale_range[0]), np.log(scale_range[1])
    k = torch.from_numpy(np.exp(rng.uniform(lo, hi, (x.shape[0], 1, 1))).astype(np.float32)).to(x.device)
    y = y.clone()
    y[..., 4:7] = y[..., 4:7] * k
    return x * k, y


def odometer_loss(pred: Tensor, target: Tensor, out_mean: Tensor, out_std: Tensor) -> tuple[Tensor, Tensor]:
    """(contact BCE, smooth-L1 of the normalised regression targets)."""
    bce = torch.nn.functional.binary_cross_entropy_with_logits(pred[..., SL_CONTACT], target[..., SL_CONTACT])
    reg = torch.nn.functional.smooth_l1_loss(pred[..., 4:], ((target - out_mean) / out_std)[..., 4:], beta=0.5)
    return bce, reg


def _stats(a: Arrays) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    x, y = torch.from_numpy(a.inputs), torch.from_numpy(a.targets)
    out_mean, out_std = y.mean(0), y.std(0).clamp_min(1e-3)
    out_mean[SL_CONTACT], out_std[SL_CONTACT] = 0.0, 1.0
    return x.mean(0), x.std(0).clamp_min(1e-3), out_mean, out_std


def windows_loss(model: BodyOdometer, groups: list[tuple[Tensor, Tensor]]) -> tuple[Tensor, Tensor]:
    """`odometer_loss` over the groups of `data.sample_windows`, each group weighted by its windows: a frame in a
    short window is then weighted up as much as it is sampled less often, so every frame counts alike."""
    windows = sum(x.shape[0] for x, _ in groups)
    bce = reg = torch.zeros((), device=groups[0][0].device)
    for x, y in groups:
        b, r = odometer_loss(model.net((x - model.in_mean) / model.in_std), y, model.out_mean, model.out_std)
        w = x.shape[0] / windows
        bce, reg = bce + w * b, reg + w * r
    return bce, reg


@torch.no_grad()
def _val_loss(model: BodyOdometer, val: Arrays, device: str) -> dict[str, float]:
    groups = [(x.to(device), y.to(device)) for x, y in sample_windows(val, np.random.default_rng(1234), 256, 96)]
    bce, reg = windows_loss(model, groups)
    return {"val_contact_bce": float(bce), "val_regression": float(reg)}


def train(archive: str | Path, out: str | Path, cfg: TrainConfig, resume: str | Path | None = None,
          command: str = "", log=print) -> BodyOdometer:
    """Train (or continue) a run in `out`; writes out/odometer.pt, out/state.pt and out/history.json."""
    out = Path(out)
    set_threads(cfg.threads)  # a training run is its own batch job: its config owns the process
    torch.manual_seed(cfg.seed)
    train_a, val_a, held = _data(Path(archive), out, cfg.seed)
    in_mean, in_std, out_mean, out_std = (t.to(cfg.device) for t in _stats(train_a))
    net = OdometerNet(OdometerConfig(width=cfg.width, blocks=cfg.blocks)).to(cfg.device)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng(cfg.seed)
    step, elapsed, history = 0, 0.0, []
    if resume is not None:
        state = torch.load(resume, map_location=cfg.device, weights_only=False)  # our own run state
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        rng.bit_generator.state = state["rng"]
        step, elapsed, history = state["step"], state["elapsed"], state["history"]
    model = BodyOdometer(net, in_mean, in_std, out_mean, out_std)
    with np.load(archive) as data:  # the licence groups of the training data, for the model's name
        groups = sorted({str(g) for g in data["clip_groups"]})
    total = cfg.steps
    t0 = time.perf_counter() - elapsed

    def checkpoint() -> None:
        net.eval()
        history.append({"step": step, "seconds": round(time.perf_counter() - t0, 1), **_val_loss(model, val_a,
                                                                                                cfg.device)})
        net.train()
        log(json.dumps(history[-1]))
        torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "rng": rng.bit_generator.state, "step": step,
                    "elapsed": time.perf_counter() - t0, "history": history}, out / "state.pt")
        cpu = BodyOdometer(OdometerNet(net.config), in_mean.cpu(), in_std.cpu(), out_mean.cpu(), out_std.cpu(),
                           meta={"command": command, "config": asdict(cfg), "steps": step, "history": history,
                                 "groups": groups,
                                 "held_out": held, "train_frames": int(len(train_a.inputs)),
                                 "seconds": history[-1]["seconds"]})
        cpu.net.load_state_dict({k: v.cpu() for k, v in net.state_dict().items()})
        save_odometer(out / "odometer.pt", cpu)
        val = [h["val_contact_bce"] + h["val_regression"] for h in history]
        if val[-1] <= min(val):
            save_odometer(out / "odometer_best.pt", cpu)
        (out / "history.json").write_text(json.dumps(history, indent=1))

    net.train()
    while step < total:
        if cfg.minutes is not None and time.perf_counter() - t0 > 60 * cfg.minutes:
            break
        lr = cfg.lr * 0.5 * (1 + np.cos(np.pi * step / total))
        for g in opt.param_groups:
            g["lr"] = lr
        windows = [scale_augment(x.to(cfg.device), y.to(cfg.device), rng, cfg.scale_range)
                   for x, y in sample_windows(train_a, rng, cfg.batch, cfg.window)]
        bce, reg = windows_loss(model, windows)
        loss = bce + reg
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        step += 1
        if step % cfg.eval_every == 0 or step == total:
            checkpoint()
    if not history or history[-1]["step"] != step:
        checkpoint()
    return model

"""Foot plant: after the fit, a foot that stands stays where it stands.

The fit's contact terms are soft, so planted feet still creep by a few millimetres a frame, which an animation
shows as skating. This last pass finds each foot point's planted spans, pins every span at its median floor
position, and reaches the pins by turning the legs (hips, knees, ankles) and shifting the pelvis a little: a short
optimisation of per-frame offsets, kept small, smooth in time (so a pin fades in and out instead of popping) and
still fitting the 2D keypoints.

A foot point is planted on a frame when it is within `PlantConfig.max_height_m` of the floor and either the body
odometer calls it a contact or it is on the floor (`floor_m`) and slow (`slow_ms`), and when the fit keeps it within
`max_slide_m` of its span's median; spans shorter than `min_frames` are left free.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from diffopt_core.body.canonical import FOOT_JOINTS, JOINT_INDEX
from diffopt_core.geometry.rotations import axis_angle_to_rotmat

LEG_JOINTS: tuple[int, ...] = tuple(JOINT_INDEX[f"{side}_{j}"] for side in ("left", "right")
                                    for j in ("hip", "knee", "ankle"))


@dataclass(frozen=True)
class PlantConfig:
    enabled: bool = True
    """Run the pass (it also needs the foot lock on: `foot_lock` "off" turns it off)."""
    steps: int = 120
    """Adam steps of the leg offsets."""
    lr: float = 0.01
    """Adam learning rate of the offsets (radians)."""
    max_height_m: float = 0.05
    """A point is pinned only this close to the floor: a contact in the air is the odometer's mistake."""
    floor_m: float = 0.03
    """...and without the odometer's word, only this close..."""
    slow_ms: float = 0.3
    """...and slower than this (planar speed, m/s)."""
    min_frames: int = 3
    """Shorter planted spans are left free."""
    max_slide_m: float = 0.05
    """Frames where the fitted point is farther than this from its span's median position are left free: there the
    2D evidence moved the foot, which is a step or a pivot rather than a slide."""
    pin: float = 1e4
    """Weight of the squared planar pin distance (m^2): 1 cm costs 1."""
    pin_height: float = 0.1
    """Share of `pin` for the squared height above the planted height: the fitted foot's pitch decides where its
    ankle and toe stand, so pinning both at their flat-foot heights as firmly as in the plane would ask for a foot
    of another length."""
    offset: float = 1.0
    """Weight of the squared offset angle (rad^2), per leg joint and frame."""
    floor: float = 1e4
    """Weight of the squared depth of any foot point below its planted height, on every frame (m^2): a turned
    ankle must not push the toes through the floor."""
    root: float = 1e3
    """Weight of the squared pelvis shift (m^2): 1 cm costs 0.1, so the legs do most of the work."""
    smooth: float = 100.0
    """Weight of the squared frame-to-frame change of the offsets (rad^2; the pelvis shift's in m^2 x 100)."""
    keypoints_2d: float = 10.0
    """Weight of the fit's 2D term, so the legs keep to the detections (10 x the fit's: at 1 the pins won where
    they disagreed with the legs' keypoints; `docs/fit.md`, "Foot plant")."""


@dataclass
class PlantResult:
    local_rotmats: Tensor
    """(T, 22, 3, 3) with the leg offsets applied."""
    root_trans: Tensor
    """(T, 3) with the pelvis shift applied."""
    report: dict
    """Planted share, spans, pin error before and after, largest offset (report.json's `foot_plant`)."""


def planted_mask(feet: np.ndarray, planted_height: np.ndarray, fps: float, contacts: np.ndarray | None,
                 cfg: PlantConfig) -> np.ndarray:
    """(T, 4) bool: frames on which each foot point is pinned (feet (T, 4, 3) in the world, floor at y = 0)."""
    height = feet[..., 1] - planted_height
    speed = np.zeros(height.shape)  # a frame's slower neighbouring step: a span's last frame still counts
    if len(feet) >= 2:
        step = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
        speed = np.minimum(np.concatenate((step[:1], step)), np.concatenate((step, step[-1:])))
    planted = (height < cfg.floor_m) & (speed < cfg.slow_ms)
    if contacts is not None:
        planted |= contacts > 0.5
    planted &= height < cfg.max_height_m
    planted = _drop_short_spans(planted, cfg.min_frames)
    for k in range(planted.shape[1]):
        for a, b in spans(planted[:, k]):
            xz = feet[a:b, k][:, [0, 2]]
            planted[a:b, k] = np.linalg.norm(xz - np.median(xz, axis=0), axis=-1) <= cfg.max_slide_m
    return _drop_short_spans(planted, cfg.min_frames)


def _drop_short_spans(mask: np.ndarray, min_frames: int) -> np.ndarray:
    out = mask.copy()
    for k in range(mask.shape[1]):
        for a, b in spans(mask[:, k]):
            if b - a < min_frames:
                out[a:b, k] = False
    return out


def spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True in a (T,) bool array."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def pin_targets(feet: np.ndarray, planted_height: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(T, 4, 3) pins: each planted span's median planar position, at the point's planted height (NaN off-span)."""
    targets = np.full(feet.shape, np.nan)
    for k in range(mask.shape[1]):
        for a, b in spans(mask[:, k]):
            xz = np.median(feet[a:b, k][:, [0, 2]], axis=0)
            targets[a:b, k] = (xz[0], planted_height[k], xz[1])
    return targets


def plant_feet(local_rotmats: Tensor, root_trans: Tensor, rest: Tensor, fps: float, contacts: np.ndarray | None,
               forward: Callable[[Tensor, Tensor, Tensor], tuple[Tensor, Tensor]],
               loss_2d: Callable[[Tensor, Tensor], Tensor] | None, cfg: PlantConfig = PlantConfig()) -> PlantResult:
    """Pin the planted foot points of a fitted motion (world with the floor at y = 0; `rest` (22, 3) gives each
    point's planted height). `forward(R, trans, rest)` is the body's FK, `loss_2d(joints, G)` the fit's 2D term."""
    foot = list(FOOT_JOINTS)
    planted_height = rest[foot, 1].double().numpy()
    with torch.no_grad():
        joints0, _ = forward(local_rotmats, root_trans, rest)
    feet0 = joints0[:, foot].double().numpy()
    mask = planted_mask(feet0, planted_height, fps, contacts, cfg)
    report = {"planted_share": float(mask.any(1).mean()), "spans": int(sum(len(spans(mask[:, k]))
                                                                          for k in range(mask.shape[1])))}
    if not mask.any() or cfg.steps <= 0:
        return PlantResult(local_rotmats, root_trans, {**report, "steps": 0})
    targets = torch.as_tensor(np.nan_to_num(pin_targets(feet0, planted_height, mask)), dtype=local_rotmats.dtype)
    w = torch.as_tensor(mask, dtype=local_rotmats.dtype)
    omega = torch.zeros(local_rotmats.shape[0], len(LEG_JOINTS), 3, dtype=local_rotmats.dtype, requires_grad=True)
    shift = torch.zeros_like(root_trans, requires_grad=True)
    opt = torch.optim.Adam([{"params": [omega], "lr": cfg.lr}, {"params": [shift], "lr": 0.1 * cfg.lr}])
    # Adam at a fixed rate keeps jittering by about a step (0.01 rad is 9 mm at the foot); decay it to converge.
    decay = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 1.0 - 0.99 * i / cfg.steps)
    legs = list(LEG_JOINTS)

    def posed() -> Tensor:
        R = local_rotmats.clone()
        R[:, legs] = local_rotmats[:, legs] @ axis_angle_to_rotmat(omega)
        return R

    def pin_error(joints: Tensor) -> Tensor:
        return (joints[:, foot] - targets)[..., [0, 2]].norm(dim=-1)

    def height(joints: Tensor) -> Tensor:  # above the planted height (the pins' own height where w > 0)
        return joints[:, foot, 1] - rest[foot, 1]

    for _ in range(cfg.steps):
        joints, G = forward(posed(), root_trans + shift, rest)
        loss = cfg.pin * (w * (pin_error(joints).pow(2) + cfg.pin_height * height(joints).pow(2))).sum() / w.sum()
        loss = loss + cfg.floor * torch.relu(-height(joints)).pow(2).sum(-1).mean()
        loss = loss + cfg.offset * omega.pow(2).sum(-1).mean() + cfg.root * shift.pow(2).sum(-1).mean()
        if omega.shape[0] > 1:
            loss = loss + cfg.smooth * ((omega[1:] - omega[:-1]).pow(2).sum(-1).mean()
                                        + 100.0 * (shift[1:] - shift[:-1]).pow(2).sum(-1).mean())
        if loss_2d is not None and cfg.keypoints_2d > 0:
            loss = loss + cfg.keypoints_2d * loss_2d(joints, G)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        decay.step()
    with torch.no_grad():
        R, trans = posed(), root_trans + shift
        joints, _ = forward(R, trans, rest)
        before, after = pin_error(joints0)[w > 0], pin_error(joints)[w > 0]
        lift = height(joints)[w > 0].abs()
    report.update(steps=cfg.steps, pin_error_before_mm=round(1000 * float(before.mean()), 2),
                  pin_error_after_mm=round(1000 * float(after.mean()), 2),
                  planted_height_error_mm=round(1000 * float(lift.mean()), 2),
                  max_offset_deg=round(float(torch.rad2deg(omega.detach().norm(dim=-1).max())), 2),
                  max_pelvis_shift_mm=round(1000 * float(shift.detach().norm(dim=-1).max()), 2))
    return PlantResult(R.detach(), trans.detach(), report)

"""Held-out scores of an odometer against a constant-velocity baseline.

Contact F1 (probability > 0.5 against the labels, all four foot points pooled), root speed error (mean absolute
difference of planar speed, m/s), root velocity error (mean vector distance, m/s), heading-rate error (mean
absolute, deg/s) and root height error (mean absolute, m), and the speed read per band of true speed (the summed
predicted over the summed true speed of the frames in the band: 1 is unbiased). The baseline predicts the training
set's mean of every target (a constant velocity, a constant height, no turning) and, for contacts, the training
set's majority label.
"""

from __future__ import annotations

import numpy as np
import torch

from diffopt_core.odometer.data import Arrays
from diffopt_core.odometer.features import SL_CONTACT
from diffopt_core.odometer.model import BodyOdometer


def contact_f1(prob: np.ndarray, label: np.ndarray) -> float:
    pred, truth = prob > 0.5, label > 0.5
    tp = float((pred & truth).sum())
    return 2 * tp / max(float(pred.sum() + truth.sum()), 1.0)


SPEED_BANDS_MS = ((0.0, 1.0), (1.0, 1.8), (1.8, 2.5), (2.5, np.inf))


def scores(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """`pred` (N, 8) with contact probabilities in [0:4] and physical units after; `target` alike."""
    speed_p, speed_t = np.linalg.norm(pred[:, 4:6], axis=1), np.linalg.norm(target[:, 4:6], axis=1)
    out = {
        "contact_f1": contact_f1(pred[:, SL_CONTACT], target[:, SL_CONTACT]),
        "root_speed_err_ms": float(np.abs(speed_p - speed_t).mean()),
        "root_velocity_err_ms": float(np.linalg.norm(pred[:, 4:6] - target[:, 4:6], axis=1).mean()),
        "heading_rate_err_degs": float(np.degrees(np.abs(pred[:, 7] - target[:, 7])).mean()),
        "root_height_err_m": float(np.abs(pred[:, 6] - target[:, 6]).mean()),
    }
    for lo, hi in SPEED_BANDS_MS:
        sel = (speed_t >= lo) & (speed_t < hi)
        if sel.any():
            out[f"speed_read_{lo:g}-{hi:g}_ms"] = float(speed_p[sel].sum() / max(speed_t[sel].sum(), 1e-9))
    return out


@torch.no_grad()
def predict_segments(model: BodyOdometer, a: Arrays) -> np.ndarray:
    """Run the net on every segment whole (as the fit does); (N, 8) with contact probabilities."""
    out, start = [], 0
    for n in a.lengths:
        y = model.raw(torch.from_numpy(a.inputs[start:start + n])[None])[0]
        y[:, SL_CONTACT] = torch.sigmoid(y[:, SL_CONTACT])
        out.append(y.numpy())
        start += n
    return np.concatenate(out)


def evaluate(model: BodyOdometer, held_out: Arrays, train_targets: np.ndarray) -> dict[str, dict[str, float]]:
    """{"odometer": scores, "constant-velocity": scores} on the held-out arrays."""
    base = np.tile(train_targets.mean(0), (len(held_out.targets), 1))
    base[:, SL_CONTACT] = float(train_targets[:, SL_CONTACT].mean() > 0.5)
    return {"odometer": scores(predict_segments(model, held_out), held_out.targets),
            "constant-velocity": scores(base, held_out.targets)}

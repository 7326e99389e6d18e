"""The real-video table's pace check: cadence from the 2D ankles alone (`benchmarks/real_videos.py`)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from real_videos import cadence_steps_s  # noqa: E402


def _ankles(stride_hz: float, fps: float, seconds: float, sideways: bool) -> np.ndarray:
    t = np.arange(int(seconds * fps)) / fps
    kp = np.zeros((len(t), 17, 3))
    kp[..., 2] = 1.0
    swing = 40.0 * np.sin(2 * np.pi * stride_hz * t)
    axis = 0 if sideways else 1
    kp[:, 15, axis] = 300 + 25 * t + swing  # a drift (the person crossing the frame) plus the gait
    kp[:, 16, axis] = 300 + 25 * t - swing
    return kp


@pytest.mark.parametrize("stride_hz, sideways", [(0.9, False), (0.4, False), (1.4, True)])
def test_cadence_is_two_steps_per_stride(stride_hz: float, sideways: bool) -> None:
    kp = _ankles(stride_hz, 30.0, 6.0, sideways)
    assert cadence_steps_s(kp, 30.0) == pytest.approx(2 * stride_hz, abs=0.05)


def test_too_few_seen_frames_give_no_cadence() -> None:
    kp = _ankles(0.9, 30.0, 6.0, False)
    kp[40:, 15, 2] = 0.0
    assert np.isnan(cadence_steps_s(kp, 30.0))

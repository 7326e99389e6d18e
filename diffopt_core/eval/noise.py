"""Random processes shared by the scenario corruptions. Axis 0 is time (frames); randomness only from `rng`."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d


def lowpass_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma_frames: float) -> np.ndarray:
    """Gaussian-smoothed white noise with unit standard deviation per sample in expectation.

    The normalisation uses the kernel's energy, not the sample's spread, so a clip much shorter than the
    correlation time gets a near-constant offset of the right size instead of an inflated one.
    """
    white = rng.standard_normal(shape)
    if shape[0] < 2 or sigma_frames < 0.5:
        return white
    impulse = np.zeros(8 * int(np.ceil(sigma_frames)) + 1)
    impulse[impulse.size // 2] = 1.0
    gain = np.sqrt((gaussian_filter1d(impulse, sigma_frames, mode="constant") ** 2).sum())
    return gaussian_filter1d(white, sigma_frames, axis=0, mode="reflect") / gain


def bandlimited_noise(rng: np.random.Generator, shape: tuple[int, ...], fps: float, cutoff_hz: float) -> np.ndarray:
    """`lowpass_noise` with the Gaussian's sigma set from a cut-off frequency: sigma = fps / (2 pi f)."""
    return lowpass_noise(rng, shape, fps / (2 * np.pi * max(cutoff_hz, 1e-6)))


def event_spans(rng: np.random.Generator, T: int, rate: float, mean_len: float) -> list[tuple[int, int]]:
    """Random events: each frame starts one with probability `rate`; lengths are geometric with mean `mean_len`."""
    if rate <= 0:
        return []
    starts = np.flatnonzero(rng.random(T) < rate)
    lengths = rng.geometric(1.0 / max(mean_len, 1.0), size=starts.size)
    return [(int(s), int(min(T, s + n))) for s, n in zip(starts, lengths)]

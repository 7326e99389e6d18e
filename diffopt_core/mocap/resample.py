"""Resample joint trajectories to another frame rate by linear interpolation of positions (numpy).

Output frame k is at time k / fps_out from the first input frame, for every k with k / fps_out <= (T-1) / fps_in,
so the clip's duration is never extended.
"""

from __future__ import annotations

import numpy as np

from diffopt_core.errors import ConfigError


def resample_linear(x: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """(T, ...) samples at `fps_in` -> (T', ...) at `fps_out`, linearly interpolated along time."""
    if not (fps_in > 0 and fps_out > 0):
        raise ConfigError(f"frame rates must be > 0, got fps_in={fps_in}, fps_out={fps_out}")
    T = x.shape[0]
    if T < 2:
        return x.copy()
    n_out = int(np.floor((T - 1) * fps_out / fps_in + 1e-9)) + 1
    pos = np.arange(n_out) * (fps_in / fps_out)
    i0 = np.minimum(pos.astype(np.int64), T - 2)
    w = (pos - i0).reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - w) * x[i0] + w * x[i0 + 1]

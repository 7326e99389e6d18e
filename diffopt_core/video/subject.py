"""The subject's body from MediaPipe's metric world landmarks: bone lengths -> shape coefficients and height.

Per frame, the 11 distances of `body.shape_fit.LANDMARK_BONES` (thigh, shin, upper arm, forearm per side,
shoulder width, hip width, torso) between the landmarks the front-end takes as canonical joints
(`video.skeleton.DIRECT_LANDMARKS`), in metres; a bone counts in a frame only where both its ends have
visibility >= `min_visibility`. Per bone the median over those frames (at least `min_frames`), then
`body.shape_fit.fit_shape`: Cauchy-robust (a bone MediaPipe gets wrong, or one the body defines differently,
does not drag the rest), a unit-Gaussian prior on the coefficients (the shape space's units are standard
deviations) against a per-bone length uncertainty `length_sigma_m`, coefficients bounded by `bound`.

Scale: MediaPipe's world landmarks are metric only through its model's idea of a typical person (it sees a
cropped, resized image, so absolute size is mostly a prior). With a stated height (`--height-m`, the job option
`height_m`) the lengths are taken as proportions and the body is held at that height; without one the landmark
metres are used as they are (`scale = "metric"`), or, with `scale = "proportions"`, the body is held at a typical
height (1.70 m). `benchmarks/shape_estimate.py` measures both (docs/benchmarks.md, "Subject shape").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from diffopt_core.body.canonical import JOINT_INDEX, NUM_JOINTS
from diffopt_core.body.model import CanonicalBody
from diffopt_core.body.shape_fit import LANDMARK_BONES, Bone, ShapeFitConfig, fit_shape, measure_bone_lengths
from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import check_height
from diffopt_core.video.keypoints import MP_INDEX
from diffopt_core.video.skeleton import DIRECT_LANDMARKS

SCALES = ("metric", "proportions")
"""`SubjectConfig.scale`: trust the landmarks' metres, or keep the mean height."""


@dataclass(frozen=True)
class SubjectConfig:
    """How the subject's shape is estimated from the landmarks."""

    min_visibility: float = 0.7
    """Both ends of a bone need at least this MediaPipe visibility in a frame for it to count."""
    min_frames: int = 5
    """A bone measured in fewer frames is left out of the fit."""
    length_sigma_m: float = 0.015
    """Uncertainty of a bone's median length (landmark noise and the landmark/joint definition gap), metres."""
    robust_sigmas: float = 2.0
    """Cauchy scale, in units of `length_sigma_m`."""
    bound: float = 3.0
    """Largest |coefficient| (standard deviations of the shape space)."""
    scale: str = "metric"
    """Without a stated height: "metric" trusts the landmarks' metres, "proportions" holds `typical_height_m`."""
    typical_height_m: float = 1.70
    """The height "proportions" holds (the bundle's default `height_m`; the mean shape is 1.82 m tall)."""


@dataclass
class SubjectEstimate:
    """The estimated body: coefficients, its height and, per bone, what was measured and what the body has."""

    shape: np.ndarray
    """(S,) coefficients of the body it was fitted on."""
    height_m: float
    """Height of the fitted body (top of the rest mesh)."""
    height_source: str
    """"stated" (the user's), "landmarks" (MediaPipe's metres), "typical" (`SubjectConfig.typical_height_m`) or
    "mean" (nothing measured and no height stated: the mean shape)."""
    bones: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per bone: measured_m (median, scaled as fitted), fitted_m, residual_mm, frames."""
    rms_mm: float = float("nan")
    """RMS of the residuals over the fitted bones."""

    def summary(self) -> dict:
        """JSON-able: what report.json records under `subject`."""
        return {"height_m": self.height_m, "height_source": self.height_source,
                "body_shape": [float(c) for c in self.shape], "bone_rms_mm": self.rms_mm, "bones": self.bones}


def joint_bone_lengths(joints: np.ndarray, visibility: np.ndarray, min_visibility: float,
                       bones: tuple[Bone, ...] = LANDMARK_BONES) -> np.ndarray:
    """(T, 22, 3) canonical joints, (T, 22) visibilities -> (T, B) lengths, NaN where an end is not confident."""
    lengths = measure_bone_lengths(joints, bones)
    vis = np.nan_to_num(visibility)
    ok = np.stack([(vis[:, list(b.a + b.b)] >= min_visibility).all(1) for b in bones], 1)
    return np.where(ok & np.isfinite(lengths), lengths, np.nan)


def landmark_bone_lengths(world: np.ndarray, visibility: np.ndarray, min_visibility: float,
                          bones: tuple[Bone, ...] = LANDMARK_BONES) -> np.ndarray:
    """(T, 33, 3) world landmarks, (T, 33) visibilities -> (T, B) lengths, NaN where an end is not confident."""
    T = world.shape[0]
    joints = np.full((T, NUM_JOINTS, 3), np.nan)
    vis = np.zeros((T, NUM_JOINTS))
    for j_name, m_name in DIRECT_LANDMARKS.items():
        joints[:, JOINT_INDEX[j_name]] = world[:, MP_INDEX[m_name]]
        vis[:, JOINT_INDEX[j_name]] = visibility[:, MP_INDEX[m_name]]
    return joint_bone_lengths(joints, vis, min_visibility, bones)


def robust_lengths(per_frame: np.ndarray, min_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, B) lengths with NaN gaps -> (B,) medians (NaN for bones seen in fewer than `min_frames`), (B,) counts."""
    counts = np.isfinite(per_frame).sum(0)
    with np.errstate(all="ignore"):
        med = np.array([np.nanmedian(col) if n >= min_frames else np.nan for col, n in zip(per_frame.T, counts)])
    return med, counts


def fit_subject(lengths_m: np.ndarray, body: CanonicalBody, config: SubjectConfig = SubjectConfig(),
                height_m: float | None = None, counts: np.ndarray | None = None,
                bones: tuple[Bone, ...] = LANDMARK_BONES) -> SubjectEstimate:
    """(B,) median bone lengths (NaN = unmeasured) -> the subject's shape (the mean shape, or the mean proportions
    at the stated height, when nothing was measured)."""
    check_height(height_m)
    if config.scale not in SCALES:
        raise ConfigError(f"subject scale {config.scale!r} is not one of {SCALES}")
    source = "stated" if height_m is not None else "landmarks" if config.scale == "metric" else "typical"
    if source == "landmarks" and not np.isfinite(lengths_m).any():
        source = "mean"  # nothing measured: the prior alone, i.e. the mean shape
    if source == "typical":
        height_m = config.typical_height_m
    fit_cfg = ShapeFitConfig(prior=1.0, robust_scale=config.robust_sigmas, bound=config.bound)
    found = fit_shape(lengths_m, body, bones, fit_cfg, weights=np.full(len(bones), 1.0 / config.length_sigma_m),
                      height_m=height_m)
    counts = np.zeros(len(bones), dtype=int) if counts is None else counts
    table = {b.name: {"measured_m": float(found.scale * m) if np.isfinite(m) else None,
                      "fitted_m": float(f), "residual_mm": float(r * 1000.0) if np.isfinite(r) else None,
                      "frames": int(n)}
             for b, m, f, r, n in zip(bones, lengths_m, found.lengths_m, found.residual_m, counts)}
    return SubjectEstimate(found.shape, found.height_m, source, table, found.rms_mm)


def estimate_subject(world: np.ndarray, visibility: np.ndarray, body: CanonicalBody,
                     config: SubjectConfig = SubjectConfig(), height_m: float | None = None) -> SubjectEstimate:
    """(T, 33, 3) MediaPipe world landmarks (NaN where nobody was accepted), (T, 33) visibilities -> the subject."""
    per_frame = landmark_bone_lengths(world, visibility, config.min_visibility)
    lengths, counts = robust_lengths(per_frame, config.min_frames)
    return fit_subject(lengths, body, config, height_m, counts)

"""Shape coefficients from bone lengths: robust, regularised, bounded least squares on the canonical body.

One estimator for the benchmark's ground truth (mocap bone lengths, `eval.ground_truth`) and for the video
front-end's subject (MediaPipe's metric landmarks, `video.subject`). Units: metres. A bone is the distance between
two points, each the mean of one or more canonical joints (hip width: left hip to right hip; torso: hip midpoint
to shoulder midpoint). Rest joints are linear in the shape (`CanonicalBody.basis`, coefficient 1 = one standard
deviation of the Anny phenotypes the asset was built from), so each bone's rest vector is d_mean + sum_s c_s d_s
and Gauss-Newton needs only the joint rows of the shape space.

Objective (`fit_shape`): sum_b rho(w_b (l_b(c) - k L_b)) + prior |c|^2 [+ height_weight (h(c) - H)^2], with rho
the Cauchy loss (iteratively reweighted; `robust_scale` = None gives plain least squares), every |c_s| <= bound, k = 1
unless a height H is given, in which case the lengths are taken as proportions and k is fitted too (the measured
skeleton is rescaled to the stated height). h(c) is the top of the rest mesh (`CanonicalBody.height`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from diffopt_core.body.canonical import JOINT_INDEX, NUM_JOINTS, PARENTS
from diffopt_core.body.model import CanonicalBody


@dataclass(frozen=True)
class Bone:
    """A distance on the skeleton: from the mean of joints `a` to the mean of joints `b` (canonical indices)."""

    name: str
    a: tuple[int, ...]
    b: tuple[int, ...]


SKELETON_BONES: tuple[Bone, ...] = tuple(
    Bone(f"{c}", (c,), (PARENTS[c],)) for c in range(NUM_JOINTS) if PARENTS[c] >= 0)
"""The 21 bones of the canonical tree, child to parent, in joint order (`eval.ground_truth.BONE_CHILDREN`)."""


def _joints(*names: str) -> tuple[int, ...]:
    return tuple(JOINT_INDEX[n] for n in names)


LANDMARK_BONES: tuple[Bone, ...] = (
    *(Bone(f"{side}_{part}", _joints(f"{side}_{a}"), _joints(f"{side}_{b}"))
      for part, a, b in (("thigh", "hip", "knee"), ("shin", "knee", "ankle"),
                         ("upper_arm", "shoulder", "elbow"), ("forearm", "elbow", "wrist"))
      for side in ("left", "right")),
    Bone("shoulder_width", _joints("left_shoulder"), _joints("right_shoulder")),
    Bone("hip_width", _joints("left_hip"), _joints("right_hip")),
    Bone("torso", _joints("left_hip", "right_hip"), _joints("left_shoulder", "right_shoulder")),
)
"""The 11 distances a landmark detector measures directly: thigh, shin, upper arm and forearm per side, shoulder
width, hip width, torso (hip midpoint to shoulder midpoint). Their joints are the ones the video front-end takes
straight from MediaPipe's landmarks (`video.skeleton`)."""


@dataclass(frozen=True)
class ShapeFitConfig:
    """Weights and limits of `fit_shape`; the defaults reproduce the benchmark's plain least-squares fit."""

    prior: float = 1e-4
    """Weight of |c|^2 (the mean shape's pull), in the units of the squared, weighted length residuals."""
    robust_scale: float | None = None
    """Cauchy scale of a weighted length residual (metres when the weights are 1); None = plain least squares."""
    bound: float | None = None
    """Largest |coefficient| (the shape space's units: standard deviations); None = unbounded."""
    height_weight: float = 1e4
    """Weight of (h(c) - H)^2 when a height H is given (metres^-2): a near-hard constraint."""
    iters: int = 30
    """Gauss-Newton iterations (each re-weights the residuals)."""


@dataclass
class ShapeFit:
    """What `fit_shape` found: coefficients, the rest lengths they give and their residuals (metres)."""

    shape: np.ndarray
    """(S,) coefficients."""
    lengths_m: np.ndarray
    """(B,) the rest bone lengths of `shape`."""
    residual_m: np.ndarray
    """(B,) lengths_m - scale x target (NaN where the target was missing)."""
    scale: float
    """The factor applied to the target lengths: 1, or fitted when a height was given."""
    height_m: float
    """Height of the fitted body (`CanonicalBody.height`)."""

    @property
    def rms_mm(self) -> float:
        r = self.residual_m[np.isfinite(self.residual_m)]
        return float(np.sqrt(np.mean(r ** 2)) * 1000.0) if r.size else float("nan")


def bone_vectors(points: np.ndarray, bones: tuple[Bone, ...]) -> np.ndarray:
    """(..., 22, 3) joints -> (..., B, 3) vectors from each bone's `b` point to its `a` point."""
    return np.stack([points[..., list(bn.a), :].mean(-2) - points[..., list(bn.b), :].mean(-2) for bn in bones], -2)


def measure_bone_lengths(joints: np.ndarray, bones: tuple[Bone, ...]) -> np.ndarray:
    """(T, 22, 3) joints -> (T, B) lengths per frame (NaN where a joint is NaN)."""
    return np.linalg.norm(bone_vectors(np.asarray(joints, dtype=np.float64), bones), axis=-1)


def rest_bone_lengths(body: CanonicalBody, shape: np.ndarray | None, bones: tuple[Bone, ...] = SKELETON_BONES
                      ) -> np.ndarray:
    """(B,) rest lengths of the body with `shape` (None = mean shape)."""
    rest = body.rest_joints(None if shape is None else np.asarray(shape, dtype=np.float64)).numpy()
    return np.linalg.norm(bone_vectors(rest, bones), axis=-1)


def _top_vertex(body: CanonicalBody, shape: np.ndarray) -> tuple[float, np.ndarray]:
    """Height h(c) and its gradient: the rest mesh's highest vertex (y linear in c; the argmax is piecewise)."""
    V = body.num_vertices
    y = body.mean[:V, 1].numpy() + np.einsum("s,sv->v", shape, body.basis[:, :V, 1].numpy())
    top = int(np.argmax(y))
    return float(y[top]), body.basis[:, top, 1].numpy().copy()


def fit_shape(target_m: np.ndarray, body: CanonicalBody, bones: tuple[Bone, ...] = SKELETON_BONES,
              config: ShapeFitConfig = ShapeFitConfig(), weights: np.ndarray | None = None,
              height_m: float | None = None) -> ShapeFit:
    """Shape coefficients whose rest lengths of `bones` best match `target_m` (B,) metres (NaN = not measured).

    Damped Gauss-Newton with Cauchy reweighting (the module docstring's objective); `weights` (B,) scale each
    residual (1 / its standard deviation, say). With `height_m`, a scale on the targets is fitted beside the
    coefficients and the body's height is held at `height_m`.
    """
    j_mean = body.rest_joints(None).numpy()
    V = body.num_vertices
    j_basis = body.basis[:, V:V + NUM_JOINTS].numpy()  # (S, 22, 3)
    d_mean = bone_vectors(j_mean, bones)  # (B, 3)
    d_basis = bone_vectors(j_basis, bones)  # (S, B, 3)
    target = np.asarray(target_m, dtype=np.float64)
    seen = np.isfinite(target)
    w = np.ones(len(bones)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = np.where(seen, w, 0.0)
    L = np.where(seen, target, 0.0)
    S = body.num_shape
    free_scale = height_m is not None
    x = np.zeros(S + 1)
    x[S] = 1.0
    reg = np.r_[np.full(S, config.prior), 0.0]
    for _ in range(config.iters):
        shape, k = x[:S], x[S]
        d = d_mean + np.einsum("s,sbc->bc", shape, d_basis)
        length = np.linalg.norm(d, axis=-1)
        r = w * (length - k * L)
        irls = np.ones_like(r) if config.robust_scale is None else 1.0 / (1.0 + (r / config.robust_scale) ** 2)
        Jac = np.zeros((len(bones), S + 1))
        Jac[:, :S] = w[:, None] * np.einsum("bc,sbc->bs", d / length[:, None], d_basis)
        Jac[:, S] = -w * L
        A = Jac.T @ (irls[:, None] * Jac) + np.diag(reg + 1e-6)
        g = Jac.T @ (irls * r) + reg * x
        if free_scale:
            h, dh = _top_vertex(body, shape)
            hj = np.r_[dh, 0.0]
            A += config.height_weight * np.outer(hj, hj)
            g += config.height_weight * (h - height_m) * hj
        else:
            A[S, :], A[:, S], A[S, S], g[S] = 0.0, 0.0, 1.0, 0.0
        step = np.linalg.solve(A, -g)
        x = x + step
        if config.bound is not None:
            x[:S] = np.clip(x[:S], -config.bound, config.bound)
        if np.abs(step).max() < 1e-10:
            break
    shape, k = x[:S], float(x[S])
    lengths = np.linalg.norm(d_mean + np.einsum("s,sbc->bc", shape, d_basis), axis=-1)
    return ShapeFit(shape=shape, lengths_m=lengths, residual_m=np.where(seen, lengths - k * target, np.nan),
                    scale=k, height_m=body.height(shape))


def shape_at_height(body: CanonicalBody, shape: np.ndarray, height_m: float) -> np.ndarray:
    """Coefficients with the proportions of `shape` (its 21 rest bone lengths, up to one scale) and `height_m`."""
    return fit_shape(rest_bone_lengths(body, shape), body, height_m=height_m).shape

"""The world path from the body, fused with the camera where the camera can be trusted.

Inputs live in the gravity-aligned world of the start (+Y up, metres): `rel` (T, 3), the pelvis relative to the
camera centre (R^T p_cam, metric, from the perspective solve), `C` (T, 3), the SLAM camera centres (unknown scale),
`trust` (T,) in [0, 1] for the camera's translation, and the odometer's world velocity `v` (T, 3, m/s).

1. Scale: where the camera translates and is trusted, s = argmin sum_t w_t |D(rel + s C) - D(path of v)|^2 over
   displacements across `scale_window_s` (horizontal components, a few Huber re-weightings). None when the
   trusted camera moves too little to say.
2. Path: x minimises  sum_t lambda w_t |x_t - (rel_t + s C_t)|^2 + sum_t |x_{t+1} - x_t - v_t / fps|^2, a complementary
   filter: the camera fixes the long run where it is trusted (it does not drift), the body fixes the short run (it
   does not jitter with the per-frame depth), and where the camera is not trusted the body's velocity alone makes
   the path. Tridiagonal, solved per axis in O(T).
3. Camera from the person where its translation is not trusted: C = x - rel (smoothed), blended by trust.
4. Heading from travel (`travel_heading_offset`; off by default): the regressor's root yaw carries a bias of
   several degrees that the 2D keypoints barely see (a yaw moves points in depth), yet it turns the whole path when
   the motion is expressed in the body's own frame. Where the trusted camera says which way the person travels and
   the body says which way that is in its heading frame, the angle between the two is the yaw error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_banded
from scipy.ndimage import gaussian_filter1d


@dataclass(frozen=True)
class BodyPathConfig:
    scale: str = "auto"
    """SLAM scale: "stance-foot" (`fit.start.stance_foot_scale`), "body" (`body_scale`, falling back to the
    stance-foot scale where the trusted camera moves too little) or "auto": the stance-foot scale unless under it
    the person travels at less than `walk_in_place_ratio` of the body's own speed (a walk in place), then the
    body's; otherwise the blend of the two (`blend_body_weight`, `blend_max_speed_ms`)."""
    walk_in_place_ratio: float = 0.5
    blend_body_weight: float = 0.85
    """"auto" takes log s = w log(body) + (1 - w) log(stance foot): the body's scale is about twice as accurate
    (`docs/fit.md`, "SLAM scale from the body")."""
    blend_max_speed_ms: float | None = None
    """...where the body says it moves slower than this (None: at any speed; 0: never blend). The first odometer
    saturated near 2 m/s, so the blend was then limited to 1.4 m/s."""
    anchor: float = 0.1
    """lambda: weight of a trusted camera-based position against one frame's body displacement."""
    scale_window_s: float = 1.0
    """Displacements over this span are compared when estimating the SLAM scale."""
    min_trusted_motion_m: float = 0.5
    """The scale is estimated only when trusted camera-centre displacements (at the estimated scale) sum to this."""
    camera_smoothing_s: float = 0.25
    """Gaussian sigma of the camera centres taken from the person."""
    check_speed_ms: float = 0.5
    """Consistency check: only spans where the body travels faster than this are judged..."""
    check_residual: float = 0.7
    """...and a span is inconsistent when even the best positive scale leaves this share of the body's
    displacement unexplained."""
    still_camera_m: float = 1e-3
    """A camera centre that moves less than this per frame (SLAM units) stands still: where its translation is
    not trusted (the odometry fitted a rotation only), a tripod pan is taken if the person's motion agrees."""
    heading_from_travel: bool = False
    """Correct the root yaw by the angle between the camera-based and the body's direction of travel. Off: on the
    held-out benchmark it cost 5.9% G-MPJPE, and on rendered video the odometer reads MediaPipe-based poses as
    travelling 8-13 degrees sideways, so the correction turned good paths (`docs/fit.md`, "Heading from travel")."""
    heading_min_travel_m: float = 1.0
    """The yaw is corrected only when the trusted 1 s displacements, taken together, cover this much ground."""
    heading_min_agreement: float = 0.7
    """...and when, weighted, the two directions agree this well (|sum of weighted unit rotations| / weight)."""
    heading_gain: float = 0.7
    """Share of the measured angle applied: the measurement is itself a few degrees off (a scale error bends the
    camera-based direction), so a shrunk estimate did better than the whole one (`docs/fit.md`)."""
    heading_max_deg: float = 30.0
    """Larger angles are not a bias but a disagreement (a walk backwards read forwards): no correction."""


def _displacements(x: np.ndarray, k: int) -> np.ndarray:
    return x[k:] - x[:-k]


def body_scale(rel: np.ndarray, C: np.ndarray, v: np.ndarray, trust: np.ndarray, fps: float,
               cfg: BodyPathConfig) -> float | None:
    """The SLAM scale that makes the camera-based path move as the body says it moves, or None."""
    T = len(rel)
    k = max(1, min(T - 1, int(round(cfg.scale_window_s * fps))))
    if T < 3:
        return None
    dA, dC, dB = (_displacements(q[:, [0, 2]], k) for q in (rel, C, body_displacements(v, fps)))
    w = np.minimum(trust[k:], trust[:-k])
    target = dB - dA
    s = None
    weights = w.copy()
    for _ in range(4):
        den = float((weights[:, None] * dC * dC).sum())
        if den <= 1e-12:
            return None
        s = float((weights[:, None] * dC * target).sum()) / den
        r = np.linalg.norm(target - s * dC, axis=1)
        huber = 0.3 * k / fps  # metres: a 0.3 m/s mismatch
        weights = w * np.minimum(1.0, huber / np.maximum(r, 1e-9))
    if s is None or s <= 0:
        return None
    trusted_motion = float((w * np.linalg.norm(s * dC, axis=1)).sum()) / k
    return s if trusted_motion >= cfg.min_trusted_motion_m else None


def body_displacements(v: np.ndarray, fps: float) -> np.ndarray:
    """(T, 3) positions integrated from (T, 3) velocities, starting at 0."""
    return np.concatenate((np.zeros((1, 3)), np.cumsum(v[:-1] / fps, axis=0)))


def consistency_trust(rel: np.ndarray, C: np.ndarray, v: np.ndarray, fps: float, cfg: BodyPathConfig) -> np.ndarray:
    """(T,) 0 on spans where the camera's translation cannot explain how the body travels, 1 elsewhere.

    Over each span of `scale_window_s`, the body moves dB, the person relative to the camera dA and the camera dC;
    the span is inconsistent when the body travels faster than `check_speed_ms` and no positive scale s makes
    dA + s dC reach within `check_residual` |dB| of dB (a follow shot read as a pan: dC ~ 0 and dA ~ 0 while the
    legs walk). A frame takes the verdict of the spans that cover it (any inconsistent span wins).
    """
    T = len(rel)
    k = max(1, min(T - 1, int(round(cfg.scale_window_s * fps))))
    trust = np.ones(T)
    if T < 3:
        return trust
    dA, dC, dB = (_displacements(q[:, [0, 2]], k) for q in (rel, C, body_displacements(v, fps)))
    target = dB - dA
    s = np.clip((dC * target).sum(1) / np.maximum((dC * dC).sum(1), 1e-12), 0.0, None)
    resid = np.linalg.norm(target - s[:, None] * dC, axis=1) / np.maximum(np.linalg.norm(dB, axis=1), 1e-9)
    moving = np.linalg.norm(dB, axis=1) > cfg.check_speed_ms * k / fps
    for i in np.flatnonzero(moving & (resid > cfg.check_residual)):
        trust[i:i + k + 1] = 0.0
    return trust


def pan_trust(C: np.ndarray, trust: np.ndarray, checked: np.ndarray, cfg: BodyPathConfig) -> np.ndarray:
    """(T,) the camera translation's trust once a still, untrusted camera is read as a tripod pan.

    Visual odometry fits a rotation only both when the camera turns on a tripod (its centre is right: it does not
    move) and when a follow shot has too little parallax (its centre is wrong). `consistency_trust` tells the two
    apart: on a pan the person moves relative to the camera as the body says it travels. So where the centre
    stands still and was not trusted, the consistency check's verdict is the trust; elsewhere the lower of the two.
    """
    step = np.linalg.norm(np.diff(C, axis=0), axis=1)
    still = np.zeros(len(C), dtype=bool)
    if len(C) > 1:
        moving = step >= cfg.still_camera_m
        still = ~(np.concatenate((moving, [False])) | np.concatenate(([False], moving)))
    low = still & (trust < 0.5)
    return np.where(low, checked, np.minimum(trust, checked))


def mean_speed(path: np.ndarray, fps: float, window_s: float) -> float:
    """Mean horizontal speed of a (T, 3) path over spans of `window_s` (m/s), so per-frame jitter does not count."""
    k = max(1, min(len(path) - 1, int(round(window_s * fps))))
    return float(np.linalg.norm(_displacements(path[:, [0, 2]], k), axis=1).mean()) * fps / k


def fuse_path(camera_path: np.ndarray, v: np.ndarray, trust: np.ndarray, fps: float,
              cfg: BodyPathConfig) -> np.ndarray:
    """(T, 3) path from camera-based positions and body velocities (see the module docstring, step 2)."""
    T = len(camera_path)
    if T < 2:
        return camera_path.copy()
    a = cfg.anchor * trust + 1e-9
    a[0] += 1e-6  # pins the otherwise free offset when no frame is trusted
    step = v[:-1] / fps  # x_{t+1} - x_t target
    diag = a.copy()
    diag[:-1] += 1.0
    diag[1:] += 1.0
    off = -np.ones(T - 1)
    ab = np.zeros((3, T))
    ab[0, 1:], ab[1], ab[2, :-1] = off, diag, off
    out = np.empty_like(camera_path)
    for d in range(camera_path.shape[1]):
        rhs = a * camera_path[:, d]
        rhs[:-1] -= step[:, d]
        rhs[1:] += step[:, d]
        out[:, d] = solve_banded((1, 1), ab, rhs)
    if not trust.any():  # no trusted frame: start where the camera-based path starts
        out += camera_path[0] - out[0]
    return out


def camera_from_person(path: np.ndarray, rel: np.ndarray, C_scaled: np.ndarray, trust: np.ndarray, fps: float,
                       cfg: BodyPathConfig) -> np.ndarray:
    """(T, 3) camera centres: the (scaled) SLAM centres where trusted, the person's path minus the person's offset
    from the camera where not (C = p_world - R^T p_cam), smoothed in time."""
    from_person = gaussian_filter1d(path - rel, max(cfg.camera_smoothing_s * fps, 1e-3), axis=0, mode="nearest")
    return trust[:, None] * C_scaled + (1 - trust[:, None]) * from_person


def travel_heading_offset(camera_path: np.ndarray, v: np.ndarray, trust: np.ndarray, fps: float,
                          cfg: BodyPathConfig) -> float:
    """The yaw (radians, about +Y) that turns the body's direction of travel towards the camera-based one; 0 where
    the evidence is too thin (see `BodyPathConfig.heading_*`).

    Over each span of `scale_window_s`, the camera-based displacement dP and the body's own dB (both horizontal)
    give a complex product conj(dB) dP whose angle is the yaw error and whose magnitude weights it (fast, long
    spans count most). One angle for the clip: the regressor's bias is constant, and a windowed angle measured
    worse (`docs/fit.md`).
    """
    T = len(camera_path)
    k = max(1, min(T - 1, int(round(cfg.scale_window_s * fps))))
    if T < 3:
        return 0.0
    dP = _displacements(camera_path[:, [0, 2]], k)
    dB = _displacements(body_displacements(v, fps)[:, [0, 2]], k)
    w = np.minimum(trust[k:], trust[:-k])
    # In the complex plane z + i x, a yaw psi about +Y multiplies by exp(i psi) (heading = atan2(x, z)).
    zp, zb = dP[:, 1] + 1j * dP[:, 0], dB[:, 1] + 1j * dB[:, 0]
    total = (w * np.conj(zb) * zp).sum()
    strength = (w * np.abs(zb) * np.abs(zp)).sum()
    travel = float((w * np.abs(zp)).sum()) / k
    angle = float(np.angle(total))
    if travel < cfg.heading_min_travel_m or abs(total) < cfg.heading_min_agreement * strength \
            or abs(angle) > np.radians(cfg.heading_max_deg):
        return 0.0
    return cfg.heading_gain * angle

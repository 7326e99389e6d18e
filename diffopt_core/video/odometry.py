"""Monocular visual odometry on the background: per-frame camera rotation and translation up to scale.

Camera: OpenCV pinhole (x right, y down, z forward). Poses are R_cam_from_world, t_cam_from_world with the world
frame = the first camera (identity at frame 0); translation has no metric scale (see `CameraTrack`).

Method: Shi-Tomasi corners outside the person's box, tracked frame to frame with pyramidal Lucas-Kanade and a
forward-backward check. Each frame's pose is estimated against the current keyframe from the tracks that survive
since it (so per-frame noise does not accumulate; it does at keyframe changes): a rotation-only model (the
homography H = K R K^-1 of a purely rotating camera, fitted as a RANSAC Kabsch alignment of bearing vectors) and,
when the residual parallax after that rotation exceeds `parallax_px`, an essential matrix (USAC RANSAC) with
`cv2.recoverPose`. A new keyframe is taken when too few tracks survive.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from diffopt_core.errors import ConfigError
from diffopt_core.geometry.arrays import kabsch_rotations, pixels_to_rays, rays_to_pixels
from diffopt_core.video.ground import GroundConfig, fit_ground_plane


@dataclass(frozen=True)
class OdometryConfig:
    """Feature tracking and relative-pose settings (pixels are those of the downscaled frames)."""

    max_features: int = 300
    """Corners detected at each keyframe."""
    quality_level: float = 0.01
    """Shi-Tomasi quality relative to the best corner."""
    min_distance_px: float = 7.0
    """Minimum distance between corners."""
    lk_window_px: int = 15
    """Lucas-Kanade window side."""
    lk_levels: int = 3
    """Pyramid levels above the base image."""
    fb_max_px: float = 0.7
    """Largest forward-backward tracking error kept."""
    person_margin: float = 0.15
    """The person's box grows by this fraction of its size on each side before masking."""
    min_tracks: int = 40
    """Take a new keyframe when fewer tracks survive..."""
    keep_fraction: float = 0.5
    """...or when fewer than this fraction of the keyframe's corners survive."""
    ransac_px: float = 1.0
    """RANSAC inlier threshold."""
    ransac_iters: int = 128
    """Rotation-model RANSAC samples."""
    parallax_px: float = 1.5
    """Median residual after the best rotation above which translation is estimated (essential matrix)."""
    static_rotation_deg: float = 1.0
    """The camera is called static when it never turns further than this from the first frame..."""
    static_parallax_px: float = 0.75
    """...and the 90th percentile of per-frame residual parallax stays below this."""
    near_static_rotation_deg: float = 2.0
    """A camera that is not static but turns less than this and (almost) never translates is 'near-static'."""
    seed: int = 0
    """RANSAC sampling seed (results are deterministic)."""
    floor_features: int = 100
    """Extra corners in the lower image (`ground.lower_share`), where the floor is: its texture is often weak beside
    the background's corners, and the metric scale needs it tracked."""
    floor_quality_level: float = 0.001
    """Their Shi-Tomasi quality relative to the best corner there."""
    ground: GroundConfig = GroundConfig()
    """The floor plane seen between keyframe and frame, which gives the translation a metric scale."""


@dataclass
class CameraTrack:
    """Estimated cameras for T frames."""

    R_cam_from_world: np.ndarray
    """(T, 3, 3), world = first camera."""
    t_cam_from_world: np.ndarray
    """(T, 3), unit: roughly the median background depth seen at the keyframe (monocular scale is unknown)."""
    static: bool
    """The camera was judged static; rotations are then identity and translations zero."""
    max_rotation_deg: float
    """Largest rotation from the first camera before the static decision."""
    flow_px: np.ndarray
    """(T,) median background image motion since the previous frame, full-resolution pixels (0 at frame 0)."""
    parallax_px: np.ndarray
    """(T,) median residual parallax after the rotation model, downscaled pixels."""
    num_tracks: np.ndarray
    """(T,) tracks used per frame."""
    translating: np.ndarray
    """(T,) bool: the essential-matrix model was used for this frame."""
    num_keyframes: int
    motion: str = "moving"
    """'static' (identity used), 'near-static' (small reframing, estimate kept) or 'moving'."""
    keyframe: np.ndarray | None = None
    """(T,) int: the frame each pose was measured against (its keyframe; 0 for frame 0)."""
    ground_m: np.ndarray | None = None
    """(T, 3) the floor plane n / h in that keyframe's camera, in the units of the frame's translation from it
    (`video.ground`); NaN where no floor was seen or the frame did not translate."""

    def translation_trust(self, fps: float, window_s: float = 1.0, min_tracks: int = 40) -> np.ndarray:
        """(T,) how far each frame's translation can be trusted, 0..1.

        A static or near-static camera's (zero) translation is trusted. Otherwise a frame's trust is the share of
        frames within +-window_s/2 whose pose came from the essential matrix (the rotation-only model says nothing
        about translation: a follow shot it reads as a pan walks the person in place), times the share of
        `min_tracks` tracks that frame had.
        """
        T = len(self.translating)
        if self.motion in ("static", "near-static"):
            return np.ones(T)
        half = max(1, int(round(0.5 * window_s * fps)))
        cum = np.concatenate(([0.0], np.cumsum(self.translating.astype(np.float64))))
        lo, hi = np.clip(np.arange(T) - half, 0, T), np.clip(np.arange(T) + half + 1, 0, T)
        share = (cum[hi] - cum[lo]) / (hi - lo)
        return np.clip(share * np.clip(self.num_tracks / float(min_tracks), 0.0, 1.0), 0.0, 1.0)


def fit_rotation(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, config: OdometryConfig,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """RANSAC rotation-only fit x1 ~ K R K^-1 x0; returns (R, inlier mask)."""
    b0, b1 = pixels_to_rays(p0, K), pixels_to_rays(p1, K)
    n = len(p0)
    first = rng.integers(0, n, config.ransac_iters)
    idx = np.stack((first, (first + rng.integers(1, n, config.ransac_iters)) % n), axis=1)
    Rs = kabsch_rotations(b0[idx], b1[idx])
    pred = (K @ Rs @ np.linalg.inv(K)) @ np.c_[p0, np.ones(n)].T  # (B, 3, N): x1 ~ K R K^-1 x0
    pred = pred.transpose(0, 2, 1)
    err = np.linalg.norm(pred[..., :2] / pred[..., 2:3] - p1[None], axis=-1)
    inl = err < 2.0 * config.ransac_px
    best = inl.sum(1).argmax()
    mask = inl[best]
    for _ in range(2):
        R = kabsch_rotations(b0[mask][None], b1[mask][None])[0]
        res = np.linalg.norm(rays_to_pixels(b0 @ R.T, K) - p1, axis=1)
        mask = res < max(2.0 * config.ransac_px, np.median(res) * 2.0) if mask.sum() >= 3 else mask
    return R, mask


def relative_pose(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, config: OdometryConfig,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """Pose of camera 1 from camera 0 (x1 = R x0 + t) from matched pixels; returns R, t, parallax px, translating."""
    R, inl = fit_rotation(p0, p1, K, config, rng)
    resid = np.linalg.norm(rays_to_pixels(pixels_to_rays(p0, K) @ R.T, K) - p1, axis=1)
    parallax = float(np.median(resid))
    if parallax <= config.parallax_px or len(p0) < 15:
        return R, np.zeros(3), parallax, False
    E, emask = cv2.findEssentialMat(p0, p1, K, method=cv2.USAC_DEFAULT, prob=0.999, threshold=config.ransac_px)
    if E is None or E.shape != (3, 3) or emask is None or emask.sum() < max(12, 0.5 * len(p0)):
        return R, np.zeros(3), parallax, False
    _, R_e, t_e, pmask = cv2.recoverPose(E, p0, p1, K, mask=emask.copy())
    t_e = t_e[:, 0] / max(np.linalg.norm(t_e), 1e-12)
    b1 = pixels_to_rays(p1, K)
    # Parallax in radians ~ |t| sin(angle(ray, t)) / depth; with depth 1 this gives |t|.
    sin_theta = np.linalg.norm(np.cross(b1, t_e), axis=1).clip(0.2, 1.0)
    scale = float(np.median(resid / K[0, 0] / sin_theta))
    return R_e, t_e * scale, parallax, True


def _person_mask(shape: tuple[int, int], box: np.ndarray | None, margin: float) -> np.ndarray:
    mask = np.full(shape, 255, dtype=np.uint8)
    if box is not None:
        x0, y0, x1, y1 = box
        mx, my = margin * (x1 - x0), margin * (y1 - y0)
        mask[max(0, int(y0 - my)):max(0, int(np.ceil(y1 + my))), max(0, int(x0 - mx)):max(0, int(np.ceil(x1 + mx)))] = 0
    return mask


def _inside(points: np.ndarray, box: np.ndarray | None, margin: float) -> np.ndarray:
    if box is None or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    x0, y0, x1, y1 = box
    mx, my = margin * (x1 - x0), margin * (y1 - y0)
    return ((points[:, 0] > x0 - mx) & (points[:, 0] < x1 + mx) & (points[:, 1] > y0 - my) & (points[:, 1] < y1 + my))


class VisualOdometry:
    """Feed consecutive downscaled frames with `step`; read the result with `finish`."""

    def __init__(self, K_full: np.ndarray, scale: float, config: OdometryConfig = OdometryConfig()) -> None:
        if config.max_features < 8 or config.ransac_px <= 0:
            raise ConfigError("odometry needs max_features >= 8 and ransac_px > 0")
        self.config, self.scale = config, float(scale)
        self.K = np.array(K_full, dtype=np.float64)
        self.K[:2] /= self.scale
        self._rng = np.random.default_rng(config.seed)
        self._ground_rng = np.random.default_rng(config.seed + 1)
        self._kf_index = 0
        self.keyframe_of: list[int] = []
        self.ground_m: list[np.ndarray] = []
        self._prev: np.ndarray | None = None
        self._kf_pts = self._cur = np.zeros((0, 2), np.float32)
        self._kf_R, self._kf_t = np.eye(3), np.zeros(3)
        self._last_rel = (np.eye(3), np.zeros(3))
        self.R: list[np.ndarray] = []
        self.t: list[np.ndarray] = []
        self.flow: list[float] = []
        self.parallax: list[float] = []
        self.tracks: list[int] = []
        self.translating: list[bool] = []
        self.keyframes = 0
        self._kf_count = 1

    def _new_keyframe(self, gray: np.ndarray, box: np.ndarray | None, R: np.ndarray, t: np.ndarray) -> None:
        c = self.config
        mask = _person_mask(gray.shape, box, c.person_margin)
        pts = cv2.goodFeaturesToTrack(gray, c.max_features, c.quality_level, c.min_distance_px, mask=mask)
        pts = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2)
        if c.floor_features > 0:  # the floor's weaker texture, below strong background corners
            mask[: int(c.ground.lower_share * gray.shape[0])] = 0
            for x, y in pts:
                cv2.circle(mask, (int(x), int(y)), int(c.min_distance_px), 0, -1)
            low = cv2.goodFeaturesToTrack(gray, c.floor_features, c.floor_quality_level, c.min_distance_px, mask=mask)
            if low is not None:
                pts = np.concatenate((pts, low.reshape(-1, 2)))
        self._kf_pts = pts
        self._cur = self._kf_pts.copy()
        self._kf_count = max(1, len(self._kf_pts))
        self._kf_R, self._kf_t = R, t
        self._kf_index = max(len(self.R) - 1, 0)
        self.keyframes += 1

    def _track(self, gray: np.ndarray) -> np.ndarray:
        c = self.config
        lk = dict(winSize=(c.lk_window_px, c.lk_window_px), maxLevel=c.lk_levels,
                  criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(self._prev, gray, self._cur, None, **lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self._prev, nxt, None, **lk)
        fb = np.linalg.norm(back - self._cur, axis=1)
        return nxt, (st[:, 0] == 1) & (st2[:, 0] == 1) & (fb < c.fb_max_px)

    def step(self, image_bgr: np.ndarray, person_box_full: np.ndarray | None) -> None:
        """Add one frame; `person_box_full` is (x0, y0, x1, y1) in full-resolution pixels or None."""
        gray = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
        box = None if person_box_full is None else np.asarray(person_box_full, dtype=np.float64) / self.scale
        if self._prev is None:
            self._prev = gray
            self._new_keyframe(gray, box, np.eye(3), np.zeros(3))
            self._record(np.eye(3), np.zeros(3), 0.0, 0.0, len(self._cur), False)
            return
        flow, parallax, translating = 0.0, 0.0, False
        ground = np.full(3, np.nan)
        if len(self._cur) >= 8:
            nxt, ok = self._track(gray)
            ok &= ~_inside(nxt, box, 0.0)
            flow = float(np.median(np.linalg.norm(nxt[ok] - self._cur[ok], axis=1))) * self.scale if ok.any() else 0.0
            self._kf_pts, self._cur = self._kf_pts[ok], nxt[ok]
        if len(self._cur) >= 8:
            R_rel, t_rel, parallax, translating = relative_pose(self._kf_pts.astype(np.float64),
                                                                self._cur.astype(np.float64), self.K, self.config, self._rng)
            self._last_rel = (R_rel, t_rel)
            if translating:
                m = fit_ground_plane(self._kf_pts.astype(np.float64), self._cur.astype(np.float64), self.K, R_rel,
                                     t_rel, gray.shape[0], self.config.ground, self._ground_rng)
                ground = ground if m is None else m
        else:
            R_rel, t_rel = self._last_rel
        R = R_rel @ self._kf_R
        t = R_rel @ self._kf_t + t_rel
        self._record(R, t, flow, parallax, len(self._cur), translating)
        self.keyframe_of[-1], self.ground_m[-1] = self._kf_index, ground
        if len(self._cur) < max(self.config.min_tracks, self.config.keep_fraction * self._kf_count):
            self._new_keyframe(gray, box, R, t)
        self._prev = gray

    def _record(self, R: np.ndarray, t: np.ndarray, flow: float, parallax: float, n: int, translating: bool) -> None:
        self.R.append(R)
        self.t.append(t)
        self.flow.append(flow)
        self.parallax.append(parallax)
        self.tracks.append(n)
        self.translating.append(translating)
        self.keyframe_of.append(0)
        self.ground_m.append(np.full(3, np.nan))

    def finish(self) -> CameraTrack:
        """The trajectory, set to identity when the camera looks static."""
        R, t = np.stack(self.R), np.stack(self.t)
        angle = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))
        max_rot = float(angle.max()) if len(angle) else 0.0
        parallax = np.asarray(self.parallax)
        static = max_rot < self.config.static_rotation_deg and float(np.percentile(parallax, 90)) < self.config.static_parallax_px
        translating = np.asarray(self.translating)
        if static:
            R, t = np.tile(np.eye(3), (len(R), 1, 1)), np.zeros_like(t)
            motion = "static"
        elif max_rot < self.config.near_static_rotation_deg and translating.mean() < 0.1:
            motion = "near-static"
        else:
            motion = "moving"
        ground = np.stack(self.ground_m)
        if static:
            ground[:] = np.nan
        return CameraTrack(R, t, bool(static), max_rot, np.asarray(self.flow), parallax,
                           np.asarray(self.tracks), translating, self.keyframes, motion,
                           np.asarray(self.keyframe_of, dtype=np.int64), ground)

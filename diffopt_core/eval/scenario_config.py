"""Configuration of the synthetic benchmark scenarios: every corruption is a frozen dataclass field.

Units: metres, seconds, degrees (angles in configs only; code works in radians), pixels. "per 1000 px" values
scale with the person's height in the image (fx * body height / pelvis depth), so a noise level means the same
whatever the distance. Presets `easy`, `emdb-like` and `hard` are in `PRESETS`; `docs/benchmarks.md` lists their
numbers and the measured figures of the inputs they generate (`diffopt scenario --preset ...`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from diffopt_core.errors import ConfigError


@dataclass(frozen=True)
class CameraConfig:
    """A virtual operator who follows the person with a handheld or walking camera."""

    image_size: tuple[int, int] = (1080, 1920)
    """Image width and height in pixels (portrait phone video by default)."""
    focal_px: float = 1400.0
    """Focal length in pixels (fx = fy); 1400 px on a 1920 px long side is a 26 mm-equivalent phone lens."""
    distance_m: float = 3.5
    """Horizontal distance the operator keeps from the person."""
    height_m: float = 1.4
    """Camera height above the floor."""
    azimuth_deg: float = 30.0
    """Direction of the operator from the person, relative to the person's first-frame heading (0 = in front)."""
    follow_lag_s: float = 0.7
    """Time constant of the operator's position following the person (first-order lag)."""
    aim_lag_s: float = 0.2
    """Time constant of the aim following the person's pelvis."""
    shake_pos_m: float = 0.01
    """Standard deviation of hand shake in camera position, per axis."""
    shake_rot_deg: float = 0.6
    """Standard deviation of hand shake in camera rotation, per axis."""
    shake_hz: float = 2.0
    """Bandwidth of the shake (Gaussian low-pass cut-off)."""
    bob_m: float = 0.015
    """Amplitude of the vertical walking bob of a moving operator."""
    bob_hz: float = 1.8
    """Step frequency of the operator's walking bob."""


@dataclass(frozen=True)
class KeypointNoiseConfig:
    """What a 2D keypoint detector (ViTPose-like) does to the projected COCO-17 points."""

    sigma_px_per_1000: float = 5.0
    """Gaussian pixel noise per coordinate, per 1000 px of person height."""
    outlier_rate: float = 0.01
    """Probability that a keypoint is a gross outlier."""
    outlier_px_per_1000: float = 150.0
    """Scale of an outlier's displacement (half-normal), per 1000 px of person height."""
    swap_rate: float = 0.005
    """Per-frame probability that a left/right swap of the whole body starts."""
    swap_mean_frames: float = 3.0
    """Mean length of a swap, frames."""
    occlusion_rate: float = 0.01
    """Per-frame probability that a body part (an arm, a leg, the lower body) starts being occluded."""
    occlusion_mean_s: float = 0.5
    """Mean occlusion length, seconds."""
    frame_dropout_rate: float = 0.01
    """Probability that a frame has no detection at all (blur, missed track)."""
    confidence_mean: float = 0.85
    """Mean confidence of a detected, non-outlier keypoint."""


@dataclass(frozen=True)
class PoseNoiseConfig:
    """What a per-frame mesh regressor (HMR2.0-like) does to the articulation and camera-frame root orientation."""

    joint_sigma_deg: float = 4.0
    """Per-frame white angular noise on each local joint rotation, per axis."""
    joint_bias_deg: float = 4.0
    """Per-clip constant angular bias of each joint, per axis."""
    joint_slow_deg: float = 4.0
    """Temporally correlated (slow) angular noise on each joint, per axis."""
    slow_time_s: float = 0.5
    """Correlation time of the slow noise (Gaussian smoothing sigma)."""
    root_sigma_deg: float = 3.0
    """Per-frame white noise on the camera-frame root orientation, per axis."""
    root_bias_deg: float = 3.5
    """Per-clip constant bias of the camera-frame root orientation, per axis."""
    root_slow_deg: float = 3.5
    """Slow noise on the camera-frame root orientation, per axis."""
    flip_rate: float = 0.003
    """Per-frame probability that a front/back flip (180 deg about the camera's vertical axis) starts."""
    flip_mean_frames: float = 4.0
    """Mean length of a flip, frames."""
    shape_sigma: float = 0.15
    """Gaussian noise on each shape coefficient of the bundle's body shape (coefficient 0: ~0.31 m of height)."""


@dataclass(frozen=True)
class SlamConfig:
    """What monocular SLAM (DROID-SLAM-like) does to the camera trajectory."""

    scale_range: tuple[float, float] = (0.3, 3.0)
    """The unknown global translation scale is drawn log-uniformly from this range."""
    drift_fraction: float = 0.05
    """Translation drift after a path of length L is about drift_fraction * L (smooth random direction)."""
    drift_hz: float = 0.3
    """Bandwidth of the drift direction: how fast the direction of the accumulated error turns."""
    rot_drift_deg_per_s: float = 0.05
    """Rotation drift rate (random smooth axis), degrees per second."""
    gravity_aligned: bool = False
    """False: the SLAM world is the first camera's frame (as DROID-SLAM); True: a +Y-up world with a random yaw."""
    focal_error: float = 0.0
    """Relative error of the given focal length (the bundle's fx = fy = true * (1 + e), e ~ N(0, focal_error))."""


@dataclass(frozen=True)
class LandmarkNoiseConfig:
    """What a 3D landmark regressor (MediaPipe's metric world landmarks) does to joint positions; used to measure
    the subject-shape estimate (`benchmarks/shape_estimate.py`), not part of a scenario's bundle."""

    sigma_m: float = 0.02
    """Per-frame white noise on each joint position, per axis."""
    bias_m: float = 0.015
    """Per-clip constant offset of each joint (the landmark's definition against the body's joint), per axis."""
    slow_m: float = 0.015
    """Slow noise on each joint, per axis (correlation `slow_time_s`)."""
    slow_time_s: float = 0.5
    """Correlation time of the slow noise (Gaussian smoothing sigma)."""
    outlier_rate: float = 0.03
    """Share of joint-frames with a gross error."""
    outlier_m: float = 0.15
    """Scale of a gross error (|N(0, 1)| x this, random direction)."""
    occlusion_rate: float = 0.01
    """Per-frame probability that an occlusion of a body part starts (its joints' visibility drops below 0.5)."""
    occlusion_mean_s: float = 0.5
    """Mean length of an occlusion."""
    scale_sigma: float = 0.05
    """Log-normal spread of the landmarks' overall scale (the regressor's metres are an estimate)."""
    scale_shrink: float = 0.5
    """How far the regressor pulls body size towards `typical_height_m`: scale x (typical / true height)^shrink."""
    typical_height_m: float = 1.70
    """The body size the regressor's metric scale assumes."""


@dataclass(frozen=True)
class ScenarioConfig:
    """One benchmark scenario: a virtual capture of a mocap clip and its front-end corruptions."""

    name: str = "emdb-like"
    """Preset name, written into the bundle's `source`."""
    fps: float = 30.0
    """Frame rate of the generated video (the clip is resampled to it)."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    """The operator's camera."""
    keypoints: KeypointNoiseConfig = field(default_factory=KeypointNoiseConfig)
    """2D detector corruptions."""
    pose: PoseNoiseConfig = field(default_factory=PoseNoiseConfig)
    """Per-frame regressor corruptions."""
    slam: SlamConfig = field(default_factory=SlamConfig)
    """SLAM corruptions."""


EASY = ScenarioConfig(
    name="easy",
    camera=CameraConfig(image_size=(1920, 1080), distance_m=5.0, follow_lag_s=1.0, aim_lag_s=0.3,
                        shake_pos_m=0.003, shake_rot_deg=0.2, bob_m=0.005),
    keypoints=KeypointNoiseConfig(sigma_px_per_1000=2.0, outlier_rate=0.002, swap_rate=0.0, occlusion_rate=0.002,
                                  frame_dropout_rate=0.0, confidence_mean=0.9),
    pose=PoseNoiseConfig(joint_sigma_deg=3.0, joint_bias_deg=3.0, joint_slow_deg=3.0, root_sigma_deg=2.0,
                         root_bias_deg=2.0, root_slow_deg=2.0, flip_rate=0.0, shape_sigma=0.05),
    slam=SlamConfig(scale_range=(0.5, 2.0), drift_fraction=0.01, rot_drift_deg_per_s=0.02),
)
EMDB_LIKE = ScenarioConfig(name="emdb-like")
HARD = ScenarioConfig(
    name="hard",
    camera=CameraConfig(distance_m=2.5, follow_lag_s=0.4, aim_lag_s=0.15, shake_pos_m=0.03, shake_rot_deg=1.5,
                        bob_m=0.03),
    keypoints=KeypointNoiseConfig(sigma_px_per_1000=10.0, outlier_rate=0.05, swap_rate=0.03, occlusion_rate=0.03,
                                  frame_dropout_rate=0.03, confidence_mean=0.75),
    pose=PoseNoiseConfig(joint_sigma_deg=9.0, joint_bias_deg=9.0, joint_slow_deg=9.0, root_sigma_deg=7.0,
                         root_bias_deg=8.0, root_slow_deg=8.0, flip_rate=0.01, shape_sigma=0.3),
    slam=SlamConfig(scale_range=(0.2, 5.0), drift_fraction=0.12, rot_drift_deg_per_s=0.15, focal_error=0.05),
)
PRESETS: dict[str, ScenarioConfig] = {c.name: c for c in (EASY, EMDB_LIKE, HARD)}


def scenario_preset(name: str, **overrides: object) -> ScenarioConfig:
    """A preset by name, with top-level fields replaced by `overrides`."""
    if name not in PRESETS:
        raise ConfigError(f"unknown scenario preset {name!r}; choose one of {', '.join(PRESETS)}")
    return replace(PRESETS[name], **overrides)

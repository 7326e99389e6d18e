"""Video file -> track bundle (docs/bundle.md): decoding, MediaPipe keypoints, initial pose, odometry, up.

One pass over the frames: each downscaled frame goes through MediaPipe Pose, then through the odometry with the
person's box masked out. Afterwards the landmarks are turned into COCO-17 keypoints, the initial articulation
(R_cam_from_pelvis at index 0), pelvis positions in the camera (metres) and the subject's body shape from the
metric landmarks' bone lengths (`diffopt_core.video.subject`), and the cameras are expressed in a
world whose +Y is the estimated up (`diffopt_core.video.gravity`). Intrinsics: from `TrackConfig.intrinsics` when
given, else a pinhole with the principal point at the image centre and a focal length from `fov_deg` across the
longer image side (the file carries no intrinsics that OpenCV can read).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from diffopt_core.errors import VideoError
from diffopt_core.geometry.arrays import fill_gaps
from diffopt_core.io.bundle import TrackBundle, validate_bundle_arrays
from diffopt_core.jobspec import check_height
from diffopt_core.video.decode import DecodeConfig, VideoInfo, expected_frames, iter_frames, output_fps, probe_video
from diffopt_core.video.ground import floor_scales, metric_camera_path
from diffopt_core.video.gravity import GravityConfig, align_cameras, estimate_up, world_from_up
from diffopt_core.video.keypoints import MP_INDEX, LandmarkTrack, PoseConfig, PoseEstimator, mediapipe_to_coco17, track_bboxes
from diffopt_core.video.odometry import CameraTrack, OdometryConfig, VisualOdometry
from diffopt_core.video.skeleton import (fill_missing, initial_articulation, landmarks_to_canonical_joints,
                                         ray_rotation, solve_root_translation)
from diffopt_core.video.subject import SubjectConfig, SubjectEstimate, estimate_subject

DEFAULT_FOV_DEG = 60.0


@dataclass(frozen=True)
class TrackConfig:
    """Everything `track_video` can be told."""

    decode: DecodeConfig = DecodeConfig()
    """Trimming, output rate and detection resolution."""
    pose: PoseConfig = PoseConfig()
    """MediaPipe settings."""
    odometry: OdometryConfig = OdometryConfig()
    """Feature tracking and relative pose."""
    gravity: GravityConfig = GravityConfig()
    """World up."""
    fov_deg: float = DEFAULT_FOV_DEG
    """Assumed field of view across the longer image side, degrees (60 = a phone's main camera, roughly)."""
    intrinsics: tuple[float, float, float, float] | None = None
    """fx, fy, cx, cy in full-resolution pixels; overrides `fov_deg`."""
    preview_frames: int = 8
    """Frames kept for the contact sheet."""
    subject: SubjectConfig = SubjectConfig()
    """How the subject's shape and height are estimated from the landmarks (`video.subject`)."""
    height_m: float | None = None
    """The subject's height as the user states it (metres); None = from the landmarks (`subject.scale`)."""


@dataclass
class TrackResult:
    """The bundle and what it was made from."""

    bundle: TrackBundle
    info: VideoInfo
    landmarks: LandmarkTrack
    camera: CameraTrack
    up_cam0: np.ndarray
    """(3,) up direction in the first camera's frame."""
    up_source: str
    timings_s: dict[str, float]
    """Wall time per step: decode, pose, odometry, skeleton."""
    previews: list[tuple[int, np.ndarray, float, np.ndarray]] = field(default_factory=list)
    """(frame index, downscaled BGR image, scale, (17, 3) keypoints) for the contact sheet."""
    camera_scale: dict = field(default_factory=dict)
    """How the translation got its metric scale: source "floor" (`video.ground`) or "none", frames measured."""
    subject: SubjectEstimate | None = None
    """The subject's body estimated from the landmarks (the bundle's `body_shape`)."""

    def summary(self) -> dict:
        """JSON-able numbers describing the track."""
        kp = self.bundle.keypoints
        T = self.bundle.num_frames
        present = self.landmarks.present
        return {
            "frames": T, "fps": self.bundle.fps, "image_size": list(self.bundle.image_size),
            "rotation_deg": self.info.rotation_deg,
            "person_share": float(present.mean()),
            "mean_keypoint_conf": float(kp[present, :, 2].mean()) if present.any() else 0.0,
            "camera_static": self.camera.static, "camera_motion": self.camera.motion,
            "camera_max_rotation_deg": self.camera.max_rotation_deg,
            "camera_translating_share": float(self.camera.translating.mean()),
            "median_flow_px": float(np.median(self.camera.flow_px[1:])) if T > 1 else 0.0,
            "keyframes": self.camera.num_keyframes, "up_source": self.up_source,
            "camera_scale": self.camera_scale,
            "subject": None if self.subject is None else self.subject.summary(),
            "timings_s": self.timings_s,
        }


def default_intrinsics(image_size: tuple[int, int], fov_deg: float) -> np.ndarray:
    """fx, fy, cx, cy for a pinhole whose field of view across the longer side is `fov_deg`."""
    if not 5.0 <= fov_deg <= 170.0:
        raise VideoError(f"field of view {fov_deg} degrees is outside [5, 170]")
    W, H = image_size
    f = 0.5 * max(W, H) / np.tan(np.radians(fov_deg) / 2.0)
    return np.array([f, f, W / 2.0, H / 2.0])


def _intrinsics(config: TrackConfig, image_size: tuple[int, int]) -> np.ndarray:
    if config.intrinsics is None:
        return default_intrinsics(image_size, config.fov_deg)
    k = np.asarray(config.intrinsics, dtype=np.float64)
    W = image_size[0]
    if k.shape != (4,) or not np.isfinite(k).all() or not (0.1 * W <= k[0] <= 20 * W and 0.1 * W <= k[1] <= 20 * W):
        raise VideoError(f"intrinsics {config.intrinsics} must be fx, fy, cx, cy with focal lengths in "
                         f"[0.1, 20] x image width = [{0.1 * W:.0f}, {20 * W:.0f}] px")
    return k


def _run_frames(path: str | Path, info: VideoInfo, config: TrackConfig, K: np.ndarray, fps: float,
                on_progress: Callable[[int, int], None] | None
                ) -> tuple[LandmarkTrack, CameraTrack, list[tuple[int, np.ndarray, float]], dict[str, float]]:
    total = expected_frames(info, config.decode)
    keep = set(np.linspace(0, max(total - 1, 0), config.preview_frames).round().astype(int).tolist())
    images, worlds, present, frames_kept = [], [], [], []
    timings = {"decode": 0.0, "pose": 0.0, "odometry": 0.0}
    vo: VisualOdometry | None = None
    last_box: np.ndarray | None = None
    with PoseEstimator(config.pose, info.image_size, fps) as pose:
        clock = time.perf_counter()
        for frame in iter_frames(path, config.decode, info):
            now = time.perf_counter()
            timings["decode"] += now - clock
            img, world, ok = pose.process(frame.image)
            t1 = time.perf_counter()
            timings["pose"] += t1 - now
            if vo is None:
                vo = VisualOdometry(np.array([[K[0], 0, K[2]], [0, K[1], K[3]], [0, 0, 1.0]]), frame.scale, config.odometry)
            if ok:
                last_box = track_bboxes(img[None], np.array([True]), info.image_size)[0]
            vo.step(frame.image, last_box)
            clock = time.perf_counter()
            timings["odometry"] += clock - t1
            images.append(img)
            worlds.append(world)
            present.append(ok)
            if frame.index in keep:
                frames_kept.append((frame.index, frame.image, frame.scale))
            if on_progress is not None:
                on_progress(frame.index + 1, max(total, frame.index + 1))
    if vo is None or len(images) < 2:
        raise VideoError(f"{path}: only {len(images)} frame(s) in the selected range; at least 2 are needed")
    return LandmarkTrack(np.stack(images), np.stack(worlds), np.array(present)), vo.finish(), frames_kept, timings


def track_video_detailed(path: str | Path, config: TrackConfig = TrackConfig(),
                         on_progress: Callable[[int, int], None] | None = None) -> TrackResult:
    """Track one person in a video; raises VideoError for unreadable input or when nobody is found, ConfigError for
    a stated height outside `jobspec.HEIGHT_RANGE_M`."""
    check_height(config.height_m)
    info = probe_video(path)
    fps = output_fps(info, config.decode)
    K = _intrinsics(config, info.image_size)
    lms, cam, kept, timings = _run_frames(path, info, config, K, fps, on_progress)
    T, present = lms.num_frames, lms.present
    if present.sum() < 2:
        raise VideoError(f"{path}: a person was found in {int(present.sum())} of {T} frames; at least 2 are needed")
    t0 = time.perf_counter()
    intr = np.tile(K, (T, 1))
    world_cam = np.full_like(lms.world, np.nan)
    hip_px = 0.5 * (lms.image[present, MP_INDEX["left_hip"], :2] + lms.image[present, MP_INDEX["right_hip"], :2])
    world_cam[present] = np.einsum("tij,tnj->tni", ray_rotation(hip_px, intr[present]), lms.world[present])
    from diffopt_core.body.model import load_body  # noqa: PLC0415 (torch; only needed here)

    body = load_body()
    rest = body.rest_joints().detach().double().numpy()
    subject = estimate_subject(lms.world, lms.image[..., 2], body, config.subject, config.height_m)
    rotmats = initial_articulation(world_cam, present, rest)
    trans = solve_root_translation(world_cam, lms.image, intr)
    valid = np.isfinite(trans).all(1)
    root_cam = None
    if valid.sum() >= 2:
        pelvis = np.zeros((T, 3))
        pelvis[present] = landmarks_to_canonical_joints(world_cam[present], rest)[:, 0]
        pelvis = fill_missing(pelvis, present)
        root_cam = fill_gaps(trans, valid) + pelvis
    t_metric, scale_info = _metric_translation(cam, world_cam, trans, fps, config)
    up, up_source = estimate_up(world_cam, present, cam.R_cam_from_world, fps, config.gravity)
    cam_R, cam_t = align_cameras(cam.R_cam_from_world, cam.t_cam_from_world if t_metric is None else t_metric,
                                 world_from_up(up))
    keypoints = mediapipe_to_coco17(lms.image)
    keypoints[~present] = np.array([np.nan, np.nan, 0.0])
    bbox = track_bboxes(lms.image, present, info.image_size)
    timings["skeleton"] = time.perf_counter() - t0
    arrays = {"format_version": np.int64(1), "fps": np.float64(fps), "image_size": np.asarray(info.image_size),
              "keypoints": keypoints, "init_local_rotmats": rotmats, "cam_R": cam_R, "cam_t": cam_t,
              "cam_intrinsics": intr, "bbox": bbox, "init_rest_pose": np.str_("a-pose"),  # IK on the shipped body
              "cam_trust": cam.translation_trust(fps, min_tracks=config.odometry.min_tracks),
              "cam_static": np.bool_(cam.motion in ("static", "near-static")),
              "source": np.str_(f"diffopt video front-end: mediapipe pose (complexity {config.pose.model_complexity}), "
                                f"KLT odometry{f' ({cam.motion} camera)' if cam.motion != 'moving' else ''}, up from {up_source}")}
    if root_cam is not None:
        arrays["init_root_cam"] = root_cam
    if t_metric is not None:
        arrays["cam_t_metric"] = np.bool_(True)
    arrays["body_shape"] = subject.shape  # coefficients of the shipped body, as the IK above
    if config.height_m is not None:
        arrays["height_m"] = np.float64(config.height_m)
    bundle = validate_bundle_arrays(arrays, source=Path(path).name)
    previews = [(i, img, s, keypoints[i]) for i, img, s in kept]
    return TrackResult(bundle, info, lms, cam, up, up_source, timings, previews, scale_info, subject)


SOLES = ("left_heel", "right_heel", "left_foot_index", "right_foot_index")


def _metric_translation(cam: CameraTrack, world_cam: np.ndarray, trans: np.ndarray, fps: float,
                        config: TrackConfig) -> tuple[np.ndarray | None, dict]:
    """The odometry's translation in metres from the floor under the person (`video.ground`), or None."""
    if cam.static or cam.keyframe is None or not cam.translating.any():
        return None, {"source": "none", "frames_measured": 0}
    soles = world_cam[:, [MP_INDEX[n] for n in SOLES]] + trans[:, None]
    scales = floor_scales(cam.R_cam_from_world, cam.t_cam_from_world, cam.keyframe, cam.ground_m, soles)
    ground = config.odometry.ground
    found = metric_camera_path(cam.R_cam_from_world, cam.t_cam_from_world, cam.keyframe, scales, ground,
                               ground.smoothing_s * fps)
    if found is None:
        return None, {"source": "none", "frames_measured": int(np.isfinite(scales).sum())}
    t_metric, info = found
    return t_metric, {"source": "floor", **info}


def track_config(config: TrackConfig | None = None, *, fps: float | None = None, trim_start_s: float | None = None,
                 trim_end_s: float | None = None, height_m: float | None = None) -> TrackConfig:
    """`config` (default `TrackConfig()`) with the given frame rate and trim in place of its `decode` fields, and
    the stated height, if any."""
    import dataclasses  # noqa: PLC0415

    config = config or TrackConfig()
    if height_m is not None:
        config = dataclasses.replace(config, height_m=height_m)
    overrides = {k: v for k, v in (("fps", fps), ("start_s", trim_start_s), ("end_s", trim_end_s)) if v is not None}
    return dataclasses.replace(config, decode=dataclasses.replace(config.decode, **overrides)) if overrides else config


def track_video(path: str | Path, config: TrackConfig | None = None, *, fps: float | None = None,
                trim_start_s: float | None = None, trim_end_s: float | None = None, height_m: float | None = None,
                on_progress: Callable[[int, int], None] | None = None) -> TrackBundle:
    """The bundle only; keyword overrides replace `config.decode` fields and the height (`track_config`)."""
    config = track_config(config, fps=fps, trim_start_s=trim_start_s, trim_end_s=trim_end_s, height_m=height_m)
    return track_video_detailed(path, config, on_progress).bundle

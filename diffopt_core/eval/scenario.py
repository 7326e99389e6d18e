"""Scenario generator: a mocap clip -> a track bundle as a monocular front-end would produce it, plus the truth.

Pipeline (`make_scenario`): ground truth on the canonical body (`ground_truth.py`) -> a virtual operator camera
(`camera_path.operator_camera`) -> COCO-17 points projected and corrupted like a detector -> per-frame
articulation and camera-frame root corrupted like a regressor -> the camera as SLAM would report it (unknown
scale, drift, its own world). All randomness is drawn from one seed, with an independent stream per stage, so a
(clip, segment, config, seed) always gives the same bundle.
World of the truth: the clip's, +Y up, metres. Bundle conventions: docs/bundle.md.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass

import numpy as np
import torch

from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.eval.alignment import heading_from_rotmats
from diffopt_core.eval.camera_path import operator_camera, slam_camera
from diffopt_core.eval.corruption import corrupt_keypoints, corrupt_pose, corrupt_shape
from diffopt_core.eval.ground_truth import GroundTruth, MocapClip, build_ground_truth
from diffopt_core.eval.scenario_config import ScenarioConfig
from diffopt_core.geometry.arrays import project_points
from diffopt_core.io.bundle import TrackBundle, validate_bundle_arrays

_STREAMS = {"camera": 1, "keypoints": 2, "pose": 3, "shape": 4, "slam": 5, "landmarks": 6}


@dataclass
class TrueCamera:
    """The camera that really filmed the scenario, in the truth's world."""

    R: np.ndarray  # (T, 3, 3) R_cam_from_world
    t: np.ndarray  # (T, 3)
    centres: np.ndarray  # (T, 3)
    intrinsics: np.ndarray  # (T, 4)
    slam_scale: float


@dataclass
class Scenario:
    """A generated benchmark case: the bundle a method sees and everything needed to score it."""

    name: str
    bundle: TrackBundle
    truth: GroundTruth
    camera: TrueCamera
    keypoints_true: np.ndarray  # (T, 17, 2) noiseless projections
    person_px: np.ndarray  # (T,) person height in pixels
    config: ScenarioConfig
    seed: int


def stream(seed: int, clip: str, start: int, stage: str) -> np.random.Generator:
    """An independent, reproducible generator per (seed, clip, segment, stage)."""
    key = int(hashlib.sha1(f"{clip}:{start}".encode()).hexdigest()[:12], 16)
    return np.random.default_rng([int(seed), key, _STREAMS[stage]])


def true_coco_points(truth: GroundTruth, body: CanonicalBody) -> np.ndarray:
    """(T, 17, 3) COCO-17 3D points of the ground-truth body in the world."""
    with torch.no_grad():
        pts = body.coco_keypoints(torch.from_numpy(truth.joints_world), torch.from_numpy(truth.global_rotmats),
                                  torch.from_numpy(truth.body_shape))
    return pts.numpy()


def make_scenario(clip: MocapClip, config: ScenarioConfig, seed: int, start: int = 0,
                  num_frames: int | None = None, body: CanonicalBody | None = None) -> Scenario:
    """Generate the scenario for frames [start, start + num_frames) of `clip` (at `config.fps`)."""
    body = body or load_body()
    truth = build_ground_truth(clip, config.fps, start, num_frames, body)
    T, fps, cam = truth.num_frames, config.fps, config.camera
    heading0 = float(heading_from_rotmats(truth.global_rotmats[:1, 0])[0])
    R, t, centres = operator_camera(truth.joints_world[:, 0], heading0, fps, cam,
                                    stream(seed, clip.name, start, "camera"))
    W, H = cam.image_size
    K = np.tile([cam.focal_px, cam.focal_px, W / 2.0, H / 2.0], (T, 1))
    uv, depth = project_points(true_coco_points(truth, body), R, t, K)
    pelvis_depth = np.einsum("ti,ti->t", R[:, 2], truth.joints_world[:, 0]) + t[:, 2]
    person_px = cam.focal_px * body.height(torch.from_numpy(truth.body_shape)) / np.maximum(pelvis_depth, 0.1)
    keypoints = corrupt_keypoints(uv, depth, person_px, cam.image_size, fps, config.keypoints,
                                  stream(seed, clip.name, start, "keypoints"))
    init = corrupt_pose(truth.local_rotmats, R, fps, config.pose, stream(seed, clip.name, start, "pose"))
    shape = corrupt_shape(truth.body_shape, config.pose, stream(seed, clip.name, start, "shape"))
    rng_slam = stream(seed, clip.name, start, "slam")
    R_s, t_s, scale = slam_camera(R, centres, fps, config.slam, rng_slam)
    K_given = K.copy()
    K_given[:, :2] *= 1.0 + config.slam.focal_error * rng_slam.standard_normal()
    name = f"{clip.name}@{start}+{T}"
    bundle = TrackBundle(fps=fps, image_size=(W, H), keypoints=keypoints, init_local_rotmats=init, cam_R=R_s,
                         cam_t=t_s, cam_intrinsics=K_given, body_shape=shape, init_rest_pose=body.rest_pose,
                         source=f"diffopt-scenario {config.name} seed={seed} clip={name}")
    bundle = validate_bundle_arrays(bundle.to_arrays(), source=name)
    return Scenario(name=name, bundle=bundle, truth=truth,
                    camera=TrueCamera(R=R, t=t, centres=centres, intrinsics=K, slam_scale=scale),
                    keypoints_true=uv, person_px=person_px, config=config, seed=seed)


def config_dict(config: ScenarioConfig) -> dict:
    """The configuration as plain JSON-able data."""
    return asdict(config)

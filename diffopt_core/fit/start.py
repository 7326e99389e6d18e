"""From a bundle to the fit's starting point, in a gravity-aligned metric world.

1. Pelvis position in the camera frame per frame (the supplementary's "keep the person in the frustum"
   heuristic, done as the linear least-squares perspective solve of SPIN/HMR: the initial pose's 3D keypoints
   plus an unknown translation must project onto the detected 2D keypoints); frames with too few detections are
   interpolated.
2. Monocular-SLAM scale: the camera translation scale s under which, on every frame, one foot stays planted
   (robust 1D search); SLAM scale is otherwise arbitrary.
3. Gravity: the normal of the plane the planted feet move on when they cover a metre or more, else the mean torso
   direction (pelvis to spine3) of the initial poses; the world is rotated
   so that it is +Y, the first frame's heading becomes +Z and the first pelvis, projected to the floor (5th
   percentile of foot height), becomes the origin.

With a body odometer (`start="body"`, the fit's default) steps 2 and the path change (`fit.body_path`): the scale
is the one under which the trusted camera moves the person as the body's own velocity says, the path fuses the
camera-based positions with the body's velocity (the body alone where the camera's translation is not trusted),
the camera centre comes from the person there, and the floor is where the predicted contacts stand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from diffopt_core.body.canonical import FOOT_JOINTS, JOINT_INDEX
from diffopt_core.body.ik import rotation_between
from diffopt_core.body.model import CanonicalBody
from diffopt_core.fit.body_path import (BodyPathConfig, body_scale, camera_from_person, consistency_trust, fuse_path,
                                        mean_speed, pan_trust, travel_heading_offset)
from diffopt_core.geometry.arrays import fill_gaps
from diffopt_core.geometry.rotations import heading_angle, yaw_rotmat
from diffopt_core.io.bundle import TrackBundle

MIN_KEYPOINTS = 4
MISSING_WARN_SHARE = 0.10
MIN_DEPTH_M = 0.3
GROUND_MIN_EXTENT_M = 1.0
GROUND_MAX_TILT_DEG = 25.0
STANCE_RATIO_SIGMA = 0.2
STANCE_SPEED_FLOOR = 1e-3  # m/frame, keeps the ratio finite when every point is still
SCALE_SMOOTHING_S = 0.05 # depth noise of the initial poses and camera shake dwarf a foot's per-frame motion


@dataclass
class FitStart:
    """Everything the optimiser starts from (float64 tensors, output world)."""

    rest_joints: Tensor  # (22, 3)
    shape: Tensor  # (S,)
    theta_init: Tensor  # (T, 22, 3, 3) with [:, 0] = R_world_from_pelvis (phi_init)
    x_init: Tensor  # (T, 3)
    cam_R: Tensor  # (T, 3, 3) input camera, R_cam_from_world in the output world
    cam_t: Tensor  # (T, 3) metres (after the scale estimate)
    cam_K: Tensor  # (T, 4)
    keypoints: Tensor  # (T, 17, 3)
    slam_scale: float
    up_in_bundle: Tensor  # (3,) the estimated up direction in the bundle's world
    warnings: list[str]
    contacts: Tensor | None = None  # (T, 4) odometer contact probabilities of the foot points
    velocity_heading: Tensor | None = None  # (T, 2) odometer pelvis velocity in the heading frame, m/s
    cam_trust: Tensor | None = None  # (T,) trust of the input camera translation (1 = SLAM as given)
    cam_static: bool = False
    path_source: str = "camera"  # "camera" (heuristic), "fused" or "body" (no trusted camera translation)
    scale_source: str = "stance-foot"
    heading_correction_deg: float = 0.0  # the root yaw turned onto the direction of travel (`travel_heading_offset`)


def subject_shape(bundle: TrackBundle, body: CanonicalBody) -> tuple[Tensor, Tensor]:
    """Shape coefficients and rest joints; without a shape, the mean body scaled to `height_m` if given."""
    shape = torch.zeros(body.num_shape, dtype=torch.float64)
    if bundle.body_shape is not None:
        n = min(body.num_shape, len(bundle.body_shape))
        shape[:n] = torch.as_tensor(bundle.body_shape[:n], dtype=torch.float64)
        return shape, body.rest_joints(shape)
    rest = body.rest_joints(shape)
    if bundle.height_m is not None:
        rest = rest * (bundle.height_m / body.height(shape))
    return shape, rest


def solve_root_in_camera(kp3d_rel: Tensor, kp2d: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
    """Per frame, the translation t with proj(kp3d_rel + t) ~ kp2d (weighted linear least squares).

    kp3d_rel (T, N, 3) camera-frame points relative to the pelvis, kp2d (T, N, 3) pixels + confidence, K (T, 4).
    Returns t (T, 3) and a validity mask (T,).
    """
    fx, fy, cx, cy = (K[:, i, None] for i in range(4))
    u, v, w = kp2d[..., 0], kp2d[..., 1], kp2d[..., 2]
    X, Y, Z = kp3d_rel.unbind(-1)
    # fx (X + tx) = (u - cx)(Z + tz)  ->  fx tx - (u - cx) tz = (u - cx) Z - fx X, likewise for y.
    zeros = torch.zeros_like(u)
    rows_u = torch.stack((fx.expand_as(u), zeros, -(u - cx)), -1)
    rows_v = torch.stack((zeros, fy.expand_as(v), -(v - cy)), -1)
    A = torch.cat((rows_u, rows_v), 1) * torch.cat((w, w), 1)[..., None]
    b = torch.cat(((u - cx) * Z - fx * X, (v - cy) * Z - fy * Y), 1) * torch.cat((w, w), 1)
    AtA = A.transpose(1, 2) @ A + 1e-9 * torch.eye(3, dtype=A.dtype)
    t = torch.linalg.solve(AtA, (A.transpose(1, 2) @ b[..., None]))[..., 0]
    valid = ((w > 0).sum(1) >= MIN_KEYPOINTS) & (t[:, 2] > MIN_DEPTH_M)
    return t, valid


def smooth_in_time(x: Tensor, fps: float, sigma_s: float) -> Tensor:
    """Gaussian smoothing along the first axis (edges replicated); sigma in seconds."""
    sigma = sigma_s * fps
    if sigma < 0.5 or x.shape[0] < 3:
        return x
    r = int(3 * sigma)
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=x.dtype) / sigma) ** 2)
    k = k / k.sum()
    flat = x.reshape(x.shape[0], -1).T[:, None]  # (D, 1, T)
    padded = torch.nn.functional.pad(flat, (r, r), mode="replicate")
    return torch.nn.functional.conv1d(padded, k[None, None]).squeeze(1).T.reshape(x.shape)


def stance_speeds(feet_rel: Tensor, C: Tensor) -> tuple[Tensor, Tensor] | None:
    """Candidate SLAM scales (G,) on a log grid and every foot point's world speed under each, (G, T-1, K) in
    metres per frame; None when there are fewer than 3 frames or the camera centre barely moves."""
    if C.shape[0] < 3:
        return None
    dC = C[1:] - C[:-1]
    if float(dC.norm(dim=-1).sum()) < 1e-6 * max(1.0, float(C.norm(dim=-1).max())):
        return None
    da = feet_rel[1:] - feet_rel[:-1]  # (T-1, K, 3)
    grid = torch.logspace(-3, 3, 601, dtype=da.dtype)
    return grid, (da[None] + grid[:, None, None, None] * dC[None, :, None]).norm(dim=-1)


def stance_foot_scale(feet_rel: Tensor, C: Tensor) -> float:
    """SLAM scale s from the zero-velocity of the stance foot.

    feet_rel (T, K, 3): foot points (ankles, toe bases) relative to the camera, rotated into the SLAM world,
    smoothed in time; C (T, 3): SLAM camera centres, smoothed alike. A foot point's world displacement is
    d feet_rel + s dC, and on most frames one foot is planted, so s minimises, over a log grid,
    sum_t rho(slowest point's speed / fastest point's speed), rho = Geman-McClure at 0.2. The ratio, not the
    slowest speed itself: a smaller s slows every point, the swing foot's included, so under per-frame pose noise an
    absolute-speed cost prefers too small a scale (0.77 ± 0.10 of the true scale on emdb-like validation inputs,
    against 1.02 ± 0.22 for this one; `python benchmarks/scale_init.py --estimators`). No foot has to be labelled and no gravity is needed.
    Returns 1 when the camera centre barely moves (the scale then does not matter).
    """
    speeds = stance_speeds(feet_rel, C)
    if speeds is None:
        return 1.0
    grid, speed = speeds
    ratio = speed.amin(-1) / (speed.amax(-1) + STANCE_SPEED_FLOOR)
    rho = ratio**2 / (ratio**2 + STANCE_RATIO_SIGMA**2)
    return float(grid[rho.sum(1).argmin()])


def ground_normal(feet_world: Tensor, torso_up: Tensor) -> Tensor:
    """Up as the normal of the plane the planted feet walk on, when they cover enough ground; else `torso_up`.

    feet_world (T, 4, 3): ankles and toes in the metric SLAM world. The planted point of a frame is its lowest foot
    point along `torso_up`; the plane is a total-least-squares fit (smallest principal axis). It is used only when
    the points span at least GROUND_MIN_EXTENT_M along both in-plane axes' combined spread and the normal is within
    GROUND_MAX_TILT_DEG of the torso estimate (regressor bias in the spine tilts the torso by several degrees; a
    walked path does not tilt).
    """
    lowest = feet_world[torch.arange(feet_world.shape[0]), (feet_world @ torso_up).argmin(1)]
    centred = lowest - lowest.mean(0)
    _, S, Vh = torch.linalg.svd(centred, full_matrices=False)
    extent = 4.0 * float(S[0]) / np.sqrt(max(lowest.shape[0], 1))  # ~ the path's length scale
    normal = Vh[-1] * torch.sign(Vh[-1] @ torso_up)
    tilt = float(torch.rad2deg(torch.arccos((normal @ torso_up).clamp(-1, 1))))
    if extent < GROUND_MIN_EXTENT_M or tilt > GROUND_MAX_TILT_DEG:
        return torso_up
    return normal


def prepare_start(bundle: TrackBundle, body: CanonicalBody, odometer=None,  # noqa: ANN001 (BodyOdometer)
                  path: BodyPathConfig = BodyPathConfig()) -> FitStart:
    """The fit's start; the heuristic one (today's `init`) without an odometer, the body-path one with it."""
    warnings: list[str] = []
    f64 = torch.float64
    shape, rest = subject_shape(bundle, body)
    theta_cam = body.rotations_from(torch.as_tensor(bundle.init_local_rotmats, dtype=f64), bundle.init_rest_pose,
                                    rest)
    R = torch.as_tensor(bundle.cam_R, dtype=f64)
    t = torch.as_tensor(bundle.cam_t, dtype=f64)
    K = torch.as_tensor(bundle.cam_intrinsics, dtype=f64)
    kp = torch.as_tensor(bundle.keypoints, dtype=f64).clone()
    # Undetected keypoints may hold NaN (docs/bundle.md); zero them so that "NaN x confidence 0" cannot leak.
    kp[..., :2] = torch.where(kp[..., 2:] > 0, kp[..., :2], torch.zeros_like(kp[..., :2]))
    T = kp.shape[0]

    joints_c, G_c = body.forward_kinematics(theta_cam, torch.zeros(T, 3, dtype=f64), rest)
    kp3d = body.coco_keypoints(joints_c, G_c, shape if bundle.body_shape is not None else None)
    seen = (kp[..., 2] > 0).sum(1) >= MIN_KEYPOINTS
    if float((~seen).double().mean()) > MISSING_WARN_SHARE:
        warnings.append(f"the person is missing (fewer than {MIN_KEYPOINTS} keypoints) on "
                        f"{100 * float((~seen).double().mean()):.0f}% of frames (over {100 * MISSING_WARN_SHARE:.0f}%)")
    if bundle.init_root_cam is not None:
        p_cam = torch.as_tensor(bundle.init_root_cam, dtype=f64)
    else:
        p_cam, valid = solve_root_in_camera(kp3d, kp, K)
        if int(valid.sum()) == 0:
            raise_no_person()
        if int((~valid).sum()):
            warnings.append(f"{int((~valid).sum())} of {T} frames have fewer than {MIN_KEYPOINTS} usable keypoints; "
                            "their initial translation is interpolated")
        p_cam = torch.from_numpy(fill_gaps(p_cam.numpy(), valid.numpy())).to(p_cam.dtype)

    Rt = R.transpose(1, 2)
    a = (Rt @ p_cam[..., None])[..., 0]
    C = -(Rt @ t[..., None])[..., 0]
    G_w1 = Rt[:, None] @ G_c
    torso = (joints_c[:, JOINT_INDEX["spine3"]] - joints_c[:, 0])
    up = torch.nn.functional.normalize((Rt @ torso[..., None])[..., 0].mean(0), dim=0)
    feet = [JOINT_INDEX[n] for n in ("left_ankle", "left_foot", "right_ankle", "right_foot")]
    toes = joints_c[:, feet] + p_cam[:, None]
    feet_rel = smooth_in_time((Rt[:, None] @ toes[..., None])[..., 0], bundle.fps, SCALE_SMOOTHING_S)
    metric = bundle.cam_t_metric and not bundle.cam_static
    s = 1.0 if metric else stance_foot_scale(feet_rel, smooth_in_time(C, bundle.fps, SCALE_SMOOTHING_S))
    up = ground_normal(feet_rel + s * C[:, None], up)
    A = rotation_between(up, torch.tensor([0.0, 1.0, 0.0], dtype=f64))
    yaw = heading_angle(A @ G_w1[0, 0])
    M = yaw_rotmat(-yaw) @ A
    given = bundle.cam_trust is not None and not bundle.cam_static  # a static camera's zero translation is right
    trust = torch.as_tensor(bundle.cam_trust, dtype=f64) if given else torch.ones(T, dtype=f64)
    extra: dict = {"cam_trust": trust, "cam_static": bool(bundle.cam_static),
                   "scale_source": "floor" if metric else "stance-foot"}
    joints_rel = (M @ (Rt[:, None] @ joints_c[..., None]))[..., 0]  # world-oriented, pelvis at the origin
    M_path = M
    if odometer is None:
        p_w1 = a + s * C
        C_metric = s * C
        contacts = None
    else:
        odo = odometer.predict(joints_rel, bundle.fps)
        contacts = odo.contact.double()
        extra["velocity_heading"] = odo.velocity_heading.double()
        p_w1, C_metric, s, info = _body_path(a, C, s, M, odo.velocity_world.double(), trust, bundle.fps, path,
                                             check=not bundle.cam_static, base_source=extra["scale_source"])
        warnings.extend(info.pop("warnings"))
        fix = info.pop("heading_offset")
        extra["heading_correction_deg"] = float(np.degrees(fix))
        # The root turns by `fix` against the path; turning the path and camera by -fix instead keeps frame 0
        # facing +Z.
        M_path = yaw_rotmat(torch.tensor(-fix, dtype=f64)) @ M
        extra.update(info)
    root_w1 = (M_path @ p_w1[..., None])[..., 0]
    joints_w1 = joints_rel + root_w1[:, None]
    origin = torch.from_numpy(floor_origin(root_w1.numpy(), joints_w1.numpy(), rest.numpy(),
                                           None if contacts is None else contacts.numpy()))
    x_init = root_w1 - origin
    theta = theta_cam.clone()
    theta[:, 0] = M @ G_w1[:, 0]
    cam_R = R @ M_path.T
    cam_t = -(R @ C_metric[..., None])[..., 0] + (cam_R @ origin)
    return FitStart(rest_joints=rest, shape=shape, theta_init=theta, x_init=x_init, cam_R=cam_R, cam_t=cam_t,
                    cam_K=K, keypoints=kp, slam_scale=s, up_in_bundle=up, warnings=warnings, contacts=contacts,
                    **extra)


def _body_path(a: Tensor, C: Tensor, stance_scale: float, M: Tensor, v_world: Tensor, trust: Tensor, fps: float,
               cfg: BodyPathConfig, check: bool = True, base_source: str = "stance-foot"
               ) -> tuple[Tensor, Tensor, float, dict]:
    """Person path and metric camera centres in the SLAM world (see `fit.body_path`); `check` runs the
    consistency check (not for a static camera, whose zero translation is known to be right). `stance_scale` is
    the scale from `base_source`: the stance foot, or 1 for a translation the front-end made metric ("floor")."""
    to_np = lambda x: x.numpy()  # noqa: E731
    rel_M = to_np((M @ a[..., None])[..., 0])
    C_M = to_np((M @ C[..., None])[..., 0])
    v, w = to_np(v_world), to_np(trust)
    checked = consistency_trust(rel_M, C_M, v, fps, cfg) if check else np.ones_like(w)
    given = w
    w = pan_trust(C_M, given, checked, cfg)
    notes: list[str] = []
    pan = float(((given < 0.5) & (w >= 0.5)).mean())
    if pan > 0:
        notes.append(f"the odometry fitted a rotation only on {100 * pan:.0f}% of frames and the person moves there as "
                     "seen from a camera that stands still (a pan): the camera's centre is kept")
    s_body = body_scale(rel_M, C_M, v, w, fps, cfg) if cfg.scale != "stance-foot" else None
    s, source = (stance_scale, base_source) if s_body is None else (s_body, "body")
    if cfg.scale == "auto" and s_body is not None:
        body_speed = mean_speed(np.cumsum(v / fps, axis=0), fps, cfg.scale_window_s)
        stance_speed = mean_speed(rel_M + stance_scale * C_M, fps, cfg.scale_window_s)
        if body_speed > cfg.check_speed_ms and stance_speed < cfg.walk_in_place_ratio * body_speed:
            notes.append(f"under the {base_source} SLAM scale ({stance_scale:.3g}) the person would move at "
                         f"{stance_speed:.2f} m/s while the body says {body_speed:.2f} m/s: the scale comes from the "
                         f"body instead ({s_body:.3g})")
        elif base_source == "stance-foot" and (cfg.blend_max_speed_ms is None
                                                or body_speed < cfg.blend_max_speed_ms):
            k = cfg.blend_body_weight
            s, source = float(np.exp(k * np.log(s_body) + (1 - k) * np.log(stance_scale))), "stance-foot+body"
        else:
            s, source = stance_scale, base_source
    yaw = travel_heading_offset(rel_M + s * C_M, v, w, fps, cfg) if cfg.heading_from_travel else 0.0
    v = v @ to_np(yaw_rotmat(torch.tensor(yaw, dtype=torch.float64))).T
    path = fuse_path(rel_M + s * C_M, v, w, fps, cfg)
    cam = camera_from_person(path, rel_M, s * C_M, w, fps, cfg)
    back = lambda x: (M.T @ torch.from_numpy(x)[..., None])[..., 0]  # noqa: E731
    untrusted = float((w < 0.5).mean())
    info: dict = {"scale_source": source,
                  "path_source": "body" if untrusted > 0.99 else "fused", "cam_trust": torch.from_numpy(w),
                  "heading_offset": yaw, "warnings": notes}
    inconsistent = float((checked < 0.5).mean())
    if inconsistent > 0:
        info["warnings"].append(
            f"camera translation degenerate on {100 * inconsistent:.0f}% of frames: no scale of it explains how the "
            "body travels there (e.g. a follow shot read as a pan)")
    if untrusted > 0:
        info["warnings"].append(
            f"camera translation not trusted on {100 * untrusted:.0f}% of frames (the odometry fitted a rotation "
            "only, had little parallax or few tracks): there the path comes from the body odometer and the camera's "
            "translation from the person")
    return back(path), back(cam), s, info


def floor_height(joints_world: np.ndarray, rest: np.ndarray, contacts: np.ndarray | None) -> float:
    """Floor height under (T, 22, 3) joints: where the predicted `contacts` (T, 4) stand (their foot points at
    their rest height above the sole), else the 5th percentile of the toe joints minus the toes' rest height."""
    if contacts is not None and int((contacts > 0.5).sum()) >= 4:
        h = joints_world[:, list(FOOT_JOINTS), 1] - rest[list(FOOT_JOINTS), 1]
        return float(np.median(h[contacts > 0.5]))
    feet = joints_world[:, [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]], 1]
    return float(np.quantile(feet, 0.05)) - float(rest[JOINT_INDEX["left_foot"], 1])


def floor_origin(root_trans: np.ndarray, joints_world: np.ndarray, rest: np.ndarray,
                 contacts: np.ndarray | None) -> np.ndarray:
    """The origin of the fit's world: the first frame's pelvis (x, z) on the floor (`floor_height`), (3,)."""
    return np.array([root_trans[0, 0], floor_height(joints_world, rest, contacts), root_trans[0, 2]])


def raise_no_person() -> None:
    from diffopt_core.errors import BundleError

    raise BundleError([f"no frame has {MIN_KEYPOINTS} or more detected keypoints with a plausible depth"])

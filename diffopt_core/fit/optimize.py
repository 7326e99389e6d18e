"""The three-stage DiffOpt optimisation (paper Sec. 3.3, Table 1).

1. Warm-up: the motion field mimics the initial poses and the heuristic translation (L_warmup).
2. MDM guidance, alternating (a) a human step, L_Diff + articulation anchor on the field, and
   (b) a camera step, L_2D on the camera refinement (b_R, s_t, b_t, s_f).
3. Fine-tune: everything, L_Diff + L_warmup + L_2D.
Optimisation runs in float32; the result is re-evaluated in float64.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from diffopt_core import __version__
from diffopt_core.body.canonical import FOOT_JOINTS
from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.camera.refinement import CameraRefinement
from diffopt_core.errors import CancelledError
from diffopt_core.field.motion_field import MotionField, MotionSample, TensorMotion
from diffopt_core.fit.config import STRICT_FACTOR, FitConfig, fit_preset
from diffopt_core.fit.foot_plant import plant_feet
from diffopt_core.fit.losses import (foot_contact_terms, geman_mcclure_2d, heading_velocity_term, keypoint_scale,
                                     lock_points, root_acceleration, warmup_terms)
from diffopt_core.fit.start import FitStart, floor_origin, prepare_start
from diffopt_core.geometry.arrays import project_points
from diffopt_core.geometry.rotations import rotmat_to_rot6d
from diffopt_core.io.bundle import TrackBundle
from diffopt_core.io.motion import MotionData
from diffopt_core.prior.interface import MotionPrior
from diffopt_core.runtime import seeded

CURVE_EVERY = 10


@dataclass
class Progress:
    stage: str
    step: int
    total: int
    fraction: float
    """Of the whole fit, 0..1."""
    losses: dict[str, float]


@dataclass
class FitResult:
    motion: MotionData
    report: dict


@dataclass
class _Problem:
    cfg: FitConfig
    body: CanonicalBody
    start: FitStart
    motion: torch.nn.Module
    camera: CameraRefinement
    prior: MotionPrior | None
    fps: float
    generator: torch.Generator
    rest: Tensor
    theta_init: Tensor
    x_init: Tensor
    keypoints: Tensor
    kp_scale: Tensor
    theta_cam: Tensor
    x_cam: Tensor
    shape: Tensor | None
    image_size: tuple[int, int]
    contacts: Tensor | None = None
    """(T, 4) foot-lock weights, None when the foot lock is off or no odometer ran."""
    lock_moves_root: bool = True
    """`FitConfig.foot_lock_moves_root`, resolved for this bundle."""
    sds_progress: float | None = None
    """How far through the SDS stages the fit is (0..1), for the prior's timestep schedule; set by `_Runner`."""

    def sample(self) -> tuple[MotionSample, Tensor, Tensor]:
        s = self.motion()
        joints, G = self.body.forward_kinematics(s.local_rotmats, s.root_trans, self.rest)
        return s, joints, G

    def warmup(self, s: MotionSample) -> dict[str, Tensor]:
        """L_warmup. With anchor_frame="camera" the root terms compare camera-frame quantities (what the
        regressor and the frustum heuristic actually estimate), so a refined camera carries the anchor with it."""
        if self.cfg.anchor_frame == "world":
            x_target = self.x_init
            if self.cfg.anchor_follows_scale and not self.camera.static:
                x_target = x_target + (torch.exp(self.camera.log_s_t) - 1.0) * self.camera.centres_in
            return warmup_terms(s.pose_6d, s.orient_6d, s.root_trans, self.theta_init, x_target)
        R, t = self.camera.rotation(), self.camera.translation()
        orient_cam = rotmat_to_rot6d(R @ s.local_rotmats[:, 0])
        trans_cam = (R @ s.root_trans[..., None])[..., 0] + t
        return warmup_terms(s.pose_6d, orient_cam, trans_cam, self.theta_cam, self.x_cam)

    def loss_2d(self, joints: Tensor, G: Tensor) -> Tensor:
        kp3d = self.body.coco_keypoints(joints, G, self.shape)
        uv, z = self.camera.project(kp3d)
        return geman_mcclure_2d(uv, self.keypoints, self.kp_scale, self.cfg.gm_sigma_px, z)

    def sds(self, joints: Tensor) -> Tensor:
        return self.prior.sds_loss(joints, self.fps, self.generator, self.sds_progress)

    def contact(self, joints: Tensor) -> dict[str, Tensor]:
        feet = lock_points(joints, self.lock_moves_root)
        return foot_contact_terms(feet, self.contacts, self.rest[list(FOOT_JOINTS), 1], self.fps)


def _build(bundle: TrackBundle, cfg: FitConfig, prior: MotionPrior | None, body: CanonicalBody,
           odometer) -> _Problem:  # noqa: ANN001 (BodyOdometer | None)
    start = prepare_start(bundle, body, odometer if cfg.start == "body" else None, cfg.path)
    T = bundle.num_frames
    offset = start.x_init.mean(0).float()
    if cfg.motion_representation == "tensors":
        motion: torch.nn.Module = TensorMotion(T, offset)
    else:
        motion = MotionField(T, cfg.field, offset)
    if cfg.closed_form_start and not cfg.skip_warmup:
        theta = start.theta_init.float()
        motion.initialise_to(rotmat_to_rot6d(theta[:, 1:]), rotmat_to_rot6d(theta[:, 0]), start.x_init.float(),
                             cfg.closed_form_ridge)
    camera = CameraRefinement(start.cam_R, start.cam_t, start.cam_K, trust=start.cam_trust, static=start.cam_static,
                              bias_on=cfg.camera_bias_on)
    kp = start.keypoints.float()
    contacts = None
    if start.contacts is not None and cfg.foot_lock != "off":
        contacts = (start.contacts > 0.5).float() if cfg.foot_lock == "strict" else start.contacts.float()
    return _Problem(
        cfg=cfg, body=body, start=start, motion=motion, camera=camera, prior=prior, fps=bundle.fps,
        generator=torch.Generator().manual_seed(cfg.seed), rest=start.rest_joints.float(),
        theta_init=start.theta_init.float(), x_init=start.x_init.float(), keypoints=kp,
        kp_scale=keypoint_scale(kp, cfg.person_box_px), **_camera_frame_targets(start),
        shape=start.shape.float() if bundle.body_shape is not None else None, image_size=bundle.image_size,
        contacts=contacts, lock_moves_root=lock_moves_root(cfg, bundle),
    )


def lock_moves_root(cfg: FitConfig, bundle: TrackBundle) -> bool:
    """`cfg.foot_lock_moves_root` for `bundle`: "auto" moves the root unless the camera translation is metric from
    the floor."""
    if cfg.foot_lock_moves_root == "auto":
        return not bundle.cam_t_metric
    return cfg.foot_lock_moves_root == "always"


def _camera_frame_targets(start: FitStart) -> dict[str, Tensor]:
    R, t = start.cam_R.float(), start.cam_t.float()
    theta = start.theta_init.float().clone()
    theta[:, 0] = R @ theta[:, 0]
    return {"theta_cam": theta, "x_cam": (R @ start.x_init.float()[..., None])[..., 0] + t}


SDS_STAGES = ("single", "guidance", "finetune")


class _Runner:
    """Runs the stages, records curves and timings, reports progress, honours cancel."""

    def __init__(self, p: _Problem, total: int, on_progress, should_cancel, sds_total: int = 0) -> None:
        self.p, self.total, self.done = p, max(total, 1), 0
        self.sds_total, self.sds_done = sds_total, 0
        self.on_progress, self.should_cancel = on_progress, should_cancel
        self.stages: list[dict] = []

    def run(self, name: str, steps: int, step_fn: Callable[[], dict[str, Tensor]]) -> None:
        if steps <= 0:
            return
        t0 = time.perf_counter()
        curve: list[dict[str, float]] = []
        first: dict[str, float] = {}
        values: dict[str, float] = {}
        for i in range(steps):
            if self.should_cancel is not None and self.should_cancel():
                raise CancelledError(f"cancelled during {name}, step {i} of {steps}")
            if name in SDS_STAGES:
                self.p.sds_progress = self.sds_done / max(self.sds_total - 1, 1)
                self.sds_done += 1
            values = {k: float(v) for k, v in step_fn().items()}
            if i == 0:
                first = values
            self.done += 1
            if i % CURVE_EVERY == 0 or i == steps - 1:
                curve.append({"step": i, **values})
                if self.on_progress is not None:
                    self.on_progress(Progress(name, i + 1, steps, self.done / self.total, values))
        self.stages.append({"stage": name, "steps": steps, "seconds": round(time.perf_counter() - t0, 3),
                            "first": first, "final": values, "curve": curve})


def _step(opt: torch.optim.Optimizer, terms: dict[str, Tensor], weights: dict[str, float]) -> dict[str, Tensor]:
    loss = sum(weights[k] * v for k, v in terms.items())
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    out = {k: v.detach() for k, v in terms.items()}
    out["total"] = loss.detach()
    return out


def _human_terms(p: _Problem, with_2d: bool, with_warmup_all: bool, use_sds: bool,
                 with_contacts: bool = True) -> dict[str, Tensor]:
    s, joints, G = p.sample()
    w = p.warmup(s)
    terms = {"pose": w["pose"]}
    if with_warmup_all:
        terms.update(orient=w["orient"], trans=w["trans"])
    if use_sds:
        terms["sds"] = p.sds(joints)
    if with_2d:
        terms["kp2d"] = p.loss_2d(joints, G)
        terms["cam_reg"] = p.camera.regularizer()
    if p.cfg.weights.smooth_trans > 0:
        terms["smooth"] = root_acceleration(s.root_trans)
    if p.contacts is not None and with_contacts:
        terms.update(p.contact(joints))
    if p.cfg.weights.heading_velocity > 0 and p.start.velocity_heading is not None:
        terms["heading_vel"] = heading_velocity_term(joints, p.start.velocity_heading.float(), p.fps)
    return terms


def fit(bundle: TrackBundle, config: FitConfig | None = None, prior: MotionPrior | None = None,
        on_progress: Callable[[Progress], None] | None = None,
        should_cancel: Callable[[], bool] | None = None, body: CanonicalBody | None = None,
        odometer=None) -> FitResult:  # noqa: ANN001 (BodyOdometer | None)
    """Recover the global motion of `bundle` on `body` (default: the shipped canonical body).

    `odometer` (default: the shipped one) gives the body path and the foot contacts when `config.start` is "body".
    Same config (seed) and inputs give the same result. Runs on the caller's torch threads (`runtime.set_threads`)
    and leaves the caller's random generator as it was.
    """
    cfg = config or fit_preset()
    with seeded(cfg.seed):
        return _fit(bundle, cfg, prior, on_progress, should_cancel, body or load_body(), odometer)


def _fit(bundle: TrackBundle, cfg: FitConfig, prior: MotionPrior | None,
         on_progress: Callable[[Progress], None] | None, should_cancel: Callable[[], bool] | None,
         body: CanonicalBody, odometer) -> FitResult:  # noqa: ANN001 (BodyOdometer | None)
    from diffopt_core.odometer import load_default_odometer

    t_start = time.perf_counter()
    if cfg.start == "body" and odometer is None:
        odometer = load_default_odometer()
    p = _build(bundle, cfg, prior, body, odometer)
    use_sds = cfg.use_prior and prior is not None
    warnings = list(p.start.warnings)
    if cfg.start == "body" and odometer is None:
        warnings.append("body odometer not installed: the path starts from the camera alone and the foot lock is off")
    if not use_sds:
        why = "disabled by configuration" if not cfg.use_prior else "no trained prior is available"
        warnings.append(f"motion prior OFF ({why}): stages 2 and 3 ran without the SDS term L_Diff")
    W = cfg.weights
    weights = {"pose": W.warmup_pose, "orient": W.warmup_orient, "trans": W.warmup_trans, "sds": W.sds,
               "kp2d": W.keypoints_2d, "cam_reg": W.camera_reg, "smooth": W.smooth_trans}
    lock = STRICT_FACTOR if cfg.foot_lock == "strict" else 1.0
    weights.update(contact_vel=lock * W.contact_velocity, contact_height=lock * W.contact_height,
                   floor=lock * W.floor_penetration, heading_vel=W.heading_velocity)
    guidance_weights = weights | {k: cfg.guidance_root_anchor * weights[k] for k in ("orient", "trans")}
    it = cfg.iters
    human_opt = torch.optim.Adam(p.motion.parameters(), lr=cfg.lr_field)
    camera_groups = [{"params": [p.camera.b_R, p.camera.b_t], "lr": cfg.lr_camera},
                     {"params": [p.camera.log_s_t, p.camera.log_s_f], "lr": cfg.lr_camera_scale}]
    camera_opt = torch.optim.Adam(camera_groups)
    all_opt = torch.optim.Adam([{"params": p.motion.parameters(), "lr": cfg.lr_field}, *camera_groups])
    warm, guide, tune = (0 if cfg.skip_warmup else it.warmup), it.guidance, (0 if cfg.skip_finetune else it.finetune)
    if cfg.single_stage:
        total = it.warmup + it.guidance + it.finetune
        runner = _Runner(p, total, on_progress, should_cancel, sds_total=total)
        runner.run("single", total, lambda: _step(all_opt, _human_terms(p, True, True, use_sds), weights))
    else:
        runner = _Runner(p, warm + 2 * guide + tune, on_progress, should_cancel, sds_total=guide + tune)

        def warmup_step() -> dict[str, Tensor]:
            s = p.motion()
            return _step(human_opt, p.warmup(s), weights)

        def guidance_step() -> dict[str, Tensor]:
            terms = _human_terms(p, False, cfg.guidance_root_anchor > 0, use_sds, cfg.foot_lock_in_guidance)
            out = _step(human_opt, terms, guidance_weights)
            with torch.no_grad():
                _, joints, G = p.sample()
            cam = _step(camera_opt, {"kp2d": p.loss_2d(joints, G), "cam_reg": p.camera.regularizer()}, weights)
            runner.done += 1
            out.update(kp2d=cam["kp2d"], cam_reg=cam["cam_reg"])
            return out

        runner.run("warmup", warm, warmup_step)
        runner.run("guidance", guide, guidance_step)
        runner.run("finetune", tune, lambda: _step(all_opt, _human_terms(p, True, True, use_sds), weights))
    motion, plant_report = _to_motion(p, cfg, use_sds)
    st = p.start
    report = {
        "start": {"kind": cfg.start if odometer is not None else "heuristic", "path_source": st.path_source,
                  "scale_source": st.scale_source, "camera_static": st.cam_static,
                  "heading_correction_deg": round(st.heading_correction_deg, 2),
                  "camera_trust_mean": float(st.cam_trust.mean()) if st.cam_trust is not None else 1.0,
                  "contact_share": (float((st.contacts > 0.5).any(1).double().mean())
                                    if st.contacts is not None else None)},
        "foot_lock": cfg.foot_lock if p.contacts is not None else "off",
        "foot_lock_moves_root": p.lock_moves_root if p.contacts is not None else None,
        "foot_plant": plant_report,
        "software_version": __version__, "frames": bundle.num_frames, "fps": bundle.fps,
        "prior": {"used": use_sds, "name": getattr(prior, "name", None) if use_sds else None},
        "odometer": getattr(odometer, "name", None) if cfg.start == "body" else None,
        "body": {"name": body.name, "rest_pose": body.rest_pose, "licence": body.licence,
                 "input_rest_pose": bundle.init_rest_pose},
        "slam_scale_init": p.start.slam_scale, "camera_scale_final": float(torch.exp(p.camera.log_s_t.detach())),
        "focal_scale_final": float(torch.exp(p.camera.log_s_f.detach())),
        "reprojection_px": reprojection_error_px(motion, bundle, body),
        "stages": runner.stages, "seconds_total": round(time.perf_counter() - t_start, 3), "warnings": warnings,
        "config": cfg.to_json(),
    }
    return FitResult(motion=motion, report=report)


def _to_motion(p: _Problem, cfg: FitConfig, prior_used: bool) -> tuple[MotionData, dict | None]:
    with torch.no_grad():
        s = p.motion()
        R = s.local_rotmats.double()
        trans = s.root_trans.double()
        rest = p.start.rest_joints
        joints, _ = p.body.forward_kinematics(R, trans, rest)
        cam_R, cam_t, K = p.camera.rotation().double(), p.camera.translation().double(), p.camera.intrinsics().double()
    contacts = None if p.start.contacts is None else p.start.contacts.numpy()
    m = recentre(MotionData(
        fps=p.fps, local_rotmats=R.numpy(), root_trans=trans.numpy(), rest_joints=rest.numpy(),
        joints_world=joints.numpy(), cam_R=cam_R.numpy(), cam_t=cam_t.numpy(), cam_intrinsics=K.numpy(),
        image_size=np.asarray(p.image_size, dtype=np.int64), body_model=p.body.name, body_shape=p.start.shape.numpy(),
        prior_used=prior_used, config_json=cfg.to_json(), software_version=__version__,
    ), contacts)
    if not cfg.plant.enabled or p.contacts is None:
        return m, None
    return _plant(p, cfg, m, contacts, torch.as_tensor(trans[0].numpy() - m.root_trans[0], dtype=torch.float32))


def _plant(p: _Problem, cfg: FitConfig, m: MotionData, contacts: np.ndarray, origin: Tensor
           ) -> tuple[MotionData, dict]:
    """The foot plant on the recentred motion; its 2D term moves the joints back by `origin` (`recentre`'s shift)
    into the world the camera was refined in."""
    trainable = [q for q in p.camera.parameters() if q.requires_grad]
    for q in trainable:
        q.requires_grad_(False)
    try:
        planted = plant_feet(torch.as_tensor(m.local_rotmats, dtype=torch.float32),
                             torch.as_tensor(m.root_trans, dtype=torch.float32), p.rest, p.fps, contacts,
                             p.body.forward_kinematics, lambda j, G: p.loss_2d(j + origin, G), cfg.plant)
    finally:
        for q in trainable:
            q.requires_grad_(True)
    R, trans = planted.local_rotmats.double(), planted.root_trans.double()
    with torch.no_grad():
        joints, _ = p.body.forward_kinematics(R, trans, torch.as_tensor(m.rest_joints))
    m.local_rotmats, m.root_trans, m.joints_world = R.numpy(), trans.numpy(), joints.numpy()
    return recentre(m, contacts), planted.report  # the pelvis shift moved frame 0 off the origin


def recentre(m: MotionData, contacts: np.ndarray | None = None) -> MotionData:
    """Origin at the first frame's pelvis on the floor (`fit.start.floor_origin`, from the `contacts` when given)."""
    d = floor_origin(m.root_trans, m.joints_world, m.rest_joints, contacts)
    m.root_trans = m.root_trans - d
    m.joints_world = m.joints_world - d
    m.cam_t = m.cam_t + np.einsum("tab,b->ta", m.cam_R, d)
    return m


def reprojection_error_px(m: MotionData, bundle: TrackBundle, body: CanonicalBody | None = None) -> float:
    """Mean pixel distance between the fitted COCO keypoints, projected by the refined camera, and the detections."""
    body = body or load_body()
    R = torch.as_tensor(m.local_rotmats)
    joints, G = body.forward_kinematics(R, torch.as_tensor(m.root_trans), torch.as_tensor(m.rest_joints))
    shape = torch.as_tensor(bundle.body_shape) if bundle.body_shape is not None else None
    kp3d = body.coco_keypoints(joints, G, shape).numpy()
    uv, _ = project_points(kp3d, m.cam_R, m.cam_t, m.cam_intrinsics)
    conf = bundle.keypoints[..., 2] > 0
    return float(np.linalg.norm(uv - bundle.keypoints[..., :2], axis=-1)[conf].mean())

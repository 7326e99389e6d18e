"""Loss terms of the three stages (paper Sec. 3.3)."""

from __future__ import annotations

import torch
from torch import Tensor

from diffopt_core.body.canonical import FOOT_JOINTS
from diffopt_core.geometry.rotations import rotmat_to_rot6d


def warmup_terms(sample_pose6: Tensor, sample_orient6: Tensor, sample_trans: Tensor,
                 theta_init: Tensor, x_init: Tensor) -> dict[str, Tensor]:
    """L_warmup (paper Eq. 4), split into its three parts: per-frame squared 6D / metre distances, mean over T."""
    pose6_init = rotmat_to_rot6d(theta_init[:, 1:])
    orient6_init = rotmat_to_rot6d(theta_init[:, 0])
    return {
        "pose": (sample_pose6 - pose6_init).pow(2).sum((-1, -2)).mean(),
        "orient": (sample_orient6 - orient6_init).pow(2).sum(-1).mean(),
        "trans": (sample_trans - x_init).pow(2).sum(-1).mean(),
    }


def keypoint_scale(keypoints: Tensor, box_px: float) -> Tensor:
    """Per-frame factor that rescales residuals as if the person were `box_px` tall (T,)."""
    conf = keypoints[..., 2] > 0
    big = torch.tensor(1e9, dtype=keypoints.dtype)
    y = keypoints[..., 1]
    x = keypoints[..., 0]
    h = torch.where(conf, y, -big).amax(1) - torch.where(conf, y, big).amin(1)
    w = torch.where(conf, x, -big).amax(1) - torch.where(conf, x, big).amin(1)
    size = torch.maximum(h, w)
    valid = conf.sum(1) >= 2
    median = size[valid].median() if valid.any() else torch.tensor(box_px, dtype=keypoints.dtype)
    size = torch.where(valid & (size > 1.0), size, median).clamp_min(1.0)
    return box_px / size


def geman_mcclure_2d(projected: Tensor, keypoints: Tensor, scale: Tensor, sigma: float,
                     depth: Tensor | None = None) -> Tensor:
    """L_2D (paper Eq. 7): confidence-weighted Geman-McClure of normalised reprojection residuals.

    projected (T, 17, 2), keypoints (T, 17, 3), scale (T,). rho(r) = sigma^2 r^2 / (r^2 + sigma^2), in px^2 of the
    normalised box; points behind the camera count as the largest residual.
    """
    r2 = ((projected - keypoints[..., :2]) * scale[:, None, None]).pow(2).sum(-1)
    rho = sigma**2 * r2 / (r2 + sigma**2)
    if depth is not None:
        rho = torch.where(depth > 1e-2, rho, torch.full_like(rho, sigma**2))
    conf = keypoints[..., 2]
    return (conf * rho).sum() / conf.sum().clamp_min(1e-6) / sigma**2


def root_acceleration(trans: Tensor) -> Tensor:
    if trans.shape[0] < 3:
        return trans.new_zeros(())
    return (trans[2:] - 2 * trans[1:-1] + trans[:-2]).pow(2).sum(-1).mean()


def lock_points(joints: Tensor, moves_root: bool) -> Tensor:
    """(T, 4, 3) foot points of (T, J, 3) joints for the foot lock. With `moves_root` False their gradient does not
    reach the pelvis's planar position: a planted foot is held by the legs and the root's orientation, not by
    moving the path."""
    feet = joints[:, list(FOOT_JOINTS)]
    if moves_root:
        return feet
    planar = joints[:, :1] * joints.new_tensor([1.0, 0.0, 1.0])
    return feet - planar + planar.detach()


def foot_contact_terms(feet: Tensor, contact: Tensor, planted_height: Tensor, fps: float) -> dict[str, Tensor]:
    """Foot lock: feet (T, 4, 3) world foot points, contact (T, 4) weights in [0, 1], planted_height (4,) each
    point's height when flat on the floor (y = 0).

    contact_vel: contact-weighted squared world speed (m^2/s^2), with a step's weight the smaller of its two frames';
    contact_height: contact-weighted squared height above the planted height (m^2);
    floor: squared depth below the planted height, summed over the foot points, mean over frames (m^2).
    """
    height = feet[..., 1] - planted_height
    terms = {"floor": torch.relu(-height).pow(2).sum(-1).mean()}
    if feet.shape[0] >= 2:
        w = torch.minimum(contact[1:], contact[:-1])
        speed2 = ((feet[1:] - feet[:-1]) * fps).pow(2).sum(-1)
        terms["contact_vel"] = (w * speed2).sum() / w.sum().clamp_min(1.0)
    terms["contact_height"] = (contact * height.pow(2)).sum() / contact.sum().clamp_min(1.0)
    return terms


def heading_velocity_term(joints: Tensor, target: Tensor, fps: float) -> Tensor:
    """Squared difference (m^2/s^2) between the pelvis's planar velocity in the body's heading frame and `target`
    (T, 2), the odometer's: it ties the direction of travel to the way the body faces, and the speed to the gait."""
    from diffopt_core.prior.features import heading_vectors, rotate_to_heading

    if joints.shape[0] < 2:
        return joints.new_zeros(())
    sc = heading_vectors(joints)[:-1]
    v = rotate_to_heading((joints[1:, 0] - joints[:-1, 0]) * fps, sc)[:, [0, 2]]
    return (v - 0.5 * (target[1:] + target[:-1])).pow(2).sum(-1).mean()

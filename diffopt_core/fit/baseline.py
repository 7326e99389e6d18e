"""The "init" baseline: the bundle's own per-frame poses with the heuristic translation and the input camera
(scale-estimated and gravity-aligned exactly as the fit starts)."""

from __future__ import annotations

import numpy as np

from diffopt_core import __version__
from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.fit.config import FitConfig, fit_preset
from diffopt_core.fit.start import prepare_start
from diffopt_core.fit.optimize import recentre
from diffopt_core.io.bundle import TrackBundle
from diffopt_core.io.motion import MotionData


def initial_motion(bundle: TrackBundle, config: FitConfig | None = None,
                   body: CanonicalBody | None = None, odometer=None) -> MotionData:  # noqa: ANN001
    """The start as a motion: the heuristic one (`init`) unless `odometer` is given and `config.start` is "body"."""
    cfg = config or fit_preset()
    body = body or load_body()
    start = prepare_start(bundle, body, odometer if cfg.start == "body" else None, cfg.path)
    joints, _ = body.forward_kinematics(start.theta_init, start.x_init, start.rest_joints)
    return recentre(MotionData(
        fps=bundle.fps, local_rotmats=start.theta_init.numpy(), root_trans=start.x_init.numpy(),
        rest_joints=start.rest_joints.numpy(), joints_world=joints.numpy(), cam_R=start.cam_R.numpy(),
        cam_t=start.cam_t.numpy(), cam_intrinsics=start.cam_K.numpy(),
        image_size=np.asarray(bundle.image_size, dtype=np.int64), body_model=body.name,
        body_shape=start.shape.numpy(), prior_used=False, config_json=cfg.to_json(), software_version=__version__,
    ), None if start.contacts is None else start.contacts.numpy())

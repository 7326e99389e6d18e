"""Prior samples (joint positions) to BVH files on the canonical skeleton, for viewing in Blender or a viewer.

Joint positions become local rotations by IK on the canonical body's rest skeleton (`body.ik`), so bone lengths
in the BVH are the body's, not the sample's. Units and axes are those of `io.bvh_writer` (cm, +Y up, faces +Z).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from diffopt_core.body.ik import joints_to_local_rotmats
from diffopt_core.body.model import load_body
from diffopt_core.io.bvh_writer import export_bvh
from diffopt_core.prior.features import PRIOR_FPS


def samples_to_bvh(joints: np.ndarray, stem: str | Path) -> list[Path]:
    """Write `joints` (N, T, 22, 3) as `<stem>_<i>.bvh` (with JSON sidecars); returns the BVH paths."""
    rest = load_body().rest_joints(None).to(torch.float64)
    paths = []
    for i, j in enumerate(np.asarray(joints, dtype=np.float64)):
        jt = torch.from_numpy(j)
        local = joints_to_local_rotmats(jt, rest)
        motion = SimpleNamespace(rest_joints=rest.numpy(), local_rotmats=local.numpy(), root_trans=j[:, 0],
                                 fps=PRIOR_FPS, body_model="anny-canonical-22", software_version="prior-sample")
        path = Path(f"{stem}_{i:03d}.bvh")
        export_bvh(motion, path)
        paths.append(path)
    return paths

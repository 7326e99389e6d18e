"""Score one recovered motion against a scenario's ground truth, every metric family at once.

Families (keys of the result): `local` (camera frame: MPJPE, PA-MPJPE, MPVPE, accel error; the prediction is put
in the camera frame with its own refined camera, the truth with the true camera), `glamr` (G-MPJPE, G-MPVPE in
the motion's gravity-aligned world, heading from the root rotations), `emdb2` (W-MPJPE100, WA-MPJPE100, RTE %,
jitter in 10 m/s^3, foot sliding mm) and `plausibility` (no ground truth: foot skating, ground penetration,
bone-length std, 2D reprojection error in px against the bundle's keypoints). Units: mm unless stated.
Vertices come from the canonical body's skinning (one topology for prediction and truth).
"""

from __future__ import annotations

import numpy as np
import torch

from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.eval import metrics as L
from diffopt_core.eval import plausibility as P
from diffopt_core.eval import protocols as W
from diffopt_core.eval.scenario import Scenario
from diffopt_core.io.motion import MotionData

SKIN_CHUNK = 64
METRIC_KEYS: dict[str, tuple[str, ...]] = {
    "local": ("mpjpe", "pa_mpjpe", "accel", "mpvpe"),
    "glamr": ("g_mpjpe", "g_mpvpe"),
    "emdb2": ("w_mpjpe100", "wa_mpjpe100", "rte_pct", "jitter_10ms3", "foot_sliding"),
    "plausibility": ("foot_skating", "ground_penetration", "bone_length_std", "reprojection_px"),
}
"""Every family and metric `score_motion` returns (the vertex metrics only with vertices)."""
VERTEX_METRICS = ("mpvpe", "g_mpvpe")


def nan_metrics(with_vertices: bool = True) -> dict[str, dict[str, float]]:
    """The metric dict of a failed run: NaN everywhere."""
    return {f: {k: float("nan") for k in ks if with_vertices or k not in VERTEX_METRICS}
            for f, ks in METRIC_KEYS.items()}


def skin_vertices(body: CanonicalBody, local_rotmats: np.ndarray, root_trans: np.ndarray,
                  shape: np.ndarray) -> np.ndarray:
    """(T, V, 3) posed vertices: the same linear blend skinning as `CanonicalBody.skin`, computed by blending
    the 22 joint transforms per vertex first (a dense (V, 22) weight matrix), which is ~20x faster on CPU."""
    with torch.no_grad():
        s = torch.as_tensor(shape, dtype=torch.float64)
        rest_j, verts = body.rest_joints(s), body.rest_vertices(s)
        weights = torch.zeros(verts.shape[0], rest_j.shape[0], dtype=torch.float64)
        weights.scatter_add_(1, torch.as_tensor(body.skin_joints.astype(np.int64)),
                             torch.as_tensor(body.skin_weights, dtype=torch.float64))
        out = []
        for a in range(0, local_rotmats.shape[0], SKIN_CHUNK):
            R = torch.as_tensor(local_rotmats[a:a + SKIN_CHUNK], dtype=torch.float64)
            t = torch.as_tensor(root_trans[a:a + SKIN_CHUNK], dtype=torch.float64)
            joints, G = body.forward_kinematics(R, t, rest_j)
            offset = joints - torch.einsum("tjab,jb->tja", G, rest_j)
            A = torch.einsum("vj,tjab->tvab", weights, G)
            out.append((torch.einsum("tvab,vb->tva", A, verts) + weights @ offset).numpy())
    return np.concatenate(out, axis=0)


def to_camera(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(T, N, 3) world points -> camera frame with per-frame R_cam_from_world, t."""
    return np.einsum("tij,tnj->tni", R, points) + t[:, None]


def coco_points(body: CanonicalBody, m: MotionData) -> np.ndarray:
    """(T, 17, 3) COCO-17 points of a motion in its world."""
    with torch.no_grad():
        R = torch.as_tensor(m.local_rotmats, dtype=torch.float64)
        j, G = body.forward_kinematics(R, torch.as_tensor(m.root_trans, dtype=torch.float64),
                                       torch.as_tensor(m.rest_joints, dtype=torch.float64))
        return body.coco_keypoints(j, G, torch.as_tensor(m.body_shape, dtype=torch.float64)).numpy()


def truth_vertices(scn: Scenario, body: CanonicalBody | None = None) -> np.ndarray:
    """(T, V, 3) ground-truth vertices in the truth's world (compute once per scenario)."""
    gt = scn.truth
    return skin_vertices(body or load_body(), gt.local_rotmats, gt.root_trans, gt.body_shape)


def score_motion(m: MotionData, scn: Scenario, body: CanonicalBody | None = None,
                 gt_vertices: np.ndarray | None = None, with_vertices: bool = True) -> dict[str, dict[str, float]]:
    """All metrics of motion `m` (a fit or the init baseline) on scenario `scn`.

    A motion holding NaN/Inf (a diverged fit) raises EvalInputError; the runner records it as a failure.
    """
    body = body or load_body()
    gt, cam = scn.truth, scn.camera
    if m.joints_world.shape[0] != gt.num_frames:
        raise L.EvalInputError(f"motion has {m.joints_world.shape[0]} frames, the scenario {gt.num_frames}")
    pj, gj = m.joints_world, gt.joints_world
    pj_cam, gj_cam = to_camera(pj, m.cam_R, m.cam_t), to_camera(gj, cam.R, cam.t)
    local = {"mpjpe": L.mpjpe(pj_cam, gj_cam), "pa_mpjpe": L.pa_mpjpe(pj_cam, gj_cam),
             "accel": L.accel_error(pj_cam, gj_cam)}
    pR, gR = m.local_rotmats[:, 0], gt.local_rotmats[:, 0]
    glamr = {"g_mpjpe": W.g_mpjpe(pj, gj, pR, gR)}
    if with_vertices:
        pv = skin_vertices(body, m.local_rotmats, m.root_trans, m.body_shape)
        gv = truth_vertices(scn, body) if gt_vertices is None else gt_vertices
        local["mpvpe"] = L.mpvpe(to_camera(pv, m.cam_R, m.cam_t), to_camera(gv, cam.R, cam.t), pj_cam, gj_cam)
        glamr["g_mpvpe"] = W.g_mpvpe(pv, gv, pj, gj, pR, gR)
    emdb2 = {"w_mpjpe100": W.w_mpjpe100(pj, gj), "wa_mpjpe100": W.wa_mpjpe100(pj, gj),
             "rte_pct": W.rte_percent(pj, gj), "jitter_10ms3": W.jitter(pj, scn.bundle.fps),
             "foot_sliding": W.foot_sliding(pj, gj)}
    plaus = {"foot_skating": P.foot_skating(pj), "ground_penetration": P.ground_penetration(pj),
             "bone_length_std": P.bone_length_std(pj),
             "reprojection_px": P.reprojection_error(coco_points(body, m), m.cam_R, m.cam_t, m.cam_intrinsics,
                                                     scn.bundle.keypoints)}
    return {"local": local, "glamr": glamr, "emdb2": emdb2, "plausibility": plaus}

"""Where the global error comes from: the first frame's heading and the SLAM scale, on the validation clips.

    python benchmarks/global_error_sources.py --variants fit-no-heading init-body-no-heading --seeds 0 1 2

For each variant of `trajectory_variants.py` (the same clips, scenarios and settings), G-MPJPE as scored and with
the best yaw about the first frame's pelvis (what a perfect first-frame heading would give; a 0.5 deg grid). With
`--true-scale`, the start also gets the true SLAM scale (the stance-foot estimate replaced by the truth, the
body-scale switch off), so the two sources can be compared. Prints the means over clips and seeds.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from unittest import mock

import numpy as np

from trajectory_variants import MOCAP, VALIDATION_CLIPS, VARIANTS, variant_settings

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from diffopt_core.body.model import load_body  # noqa: E402
from diffopt_core.eval.alignment import heading_from_rotmats, yaw_matrix  # noqa: E402
from diffopt_core.eval.clips import load_mocap_clip, segments  # noqa: E402
from diffopt_core.eval.scenario import make_scenario  # noqa: E402
from diffopt_core.eval.scenario_config import scenario_preset  # noqa: E402
from diffopt_core.fit import fit, fit_preset, initial_motion, start  # noqa: E402
from diffopt_core.odometer import load_default_odometer  # noqa: E402
from diffopt_core.prior import load_default_prior  # noqa: E402
from diffopt_core.runtime import set_threads  # noqa: E402

YAW_GRID = np.radians(np.arange(-180.0, 180.0, 0.5))


def first_frame_view(joints: np.ndarray, root_R: np.ndarray) -> np.ndarray:
    """(T, J, 3) joints in the glamr protocol's frame: first pelvis on the floor at the origin, first heading +Z."""
    origin = np.array([joints[0, 0, 0], 0.0, joints[0, 0, 2]])
    return (joints - origin) @ yaw_matrix(-heading_from_rotmats(root_R)[0]).T


def errors(pred: np.ndarray, pred_R: np.ndarray, gt: np.ndarray, gt_R: np.ndarray) -> tuple[float, float]:
    """(G-MPJPE, G-MPJPE after the best yaw about the first pelvis), mm; one window (the clips are 100 frames)."""
    p, g = first_frame_view(pred, pred_R), first_frame_view(gt, gt_R)
    best = min(float(np.linalg.norm(p @ yaw_matrix(a).T - g, axis=-1).mean()) for a in YAW_GRID)
    return float(np.linalg.norm(p - g, axis=-1).mean()) * 1000.0, best * 1000.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="+", default=["fit-no-heading"], choices=list(VARIANTS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--true-scale", action="store_true")
    args = ap.parse_args()
    set_threads(2)
    body, prior, odometer, cfg = load_body(), load_default_prior(), load_default_odometer(), scenario_preset("emdb-like")
    rows: dict[str, list[tuple[float, float]]] = {v: [] for v in args.variants}
    for name in VALIDATION_CLIPS:
        seg = segments(load_mocap_clip(MOCAP / name), cfg.fps, "trimmed")[0]
        for seed in args.seeds:
            scn = make_scenario(seg.clip, cfg, seed, seg.start, seg.length, body)
            for variant in args.variants:
                kind, overrides, sds = variant_settings(variant)
                if args.true_scale:
                    overrides = {**overrides, "path": {**overrides.get("path", {}), "scale": "stance-foot"}}
                fc = fit_preset("default", seed=seed, **overrides)
                truth = mock.patch.object(start, "stance_foot_scale", lambda *_: 1.0 / scn.camera.slam_scale)
                with truth if args.true_scale else contextlib.nullcontext():
                    m = (initial_motion(scn.bundle, fc, body, odometer=odometer) if kind == "init"
                         else fit(scn.bundle, fc, prior.with_config(sds), body=body, odometer=odometer).motion)
                e = errors(m.joints_world, m.local_rotmats[:, 0], scn.truth.joints_world, scn.truth.local_rotmats[:, 0])
                rows[variant].append(e)
                print(f"{Path(name).name} seed {seed} {variant}: G-MPJPE {e[0]:.1f}, best first yaw {e[1]:.1f}",
                      flush=True)
    scale = "true SLAM scale" if args.true_scale else "estimated SLAM scale"
    print(f"\n{scale}, {len(VALIDATION_CLIPS)} clips x seeds {args.seeds}\n")
    print("| variant | G-MPJPE | with the best first-frame yaw |\n|---|---:|---:|")
    for variant, r in rows.items():
        g, y = np.mean(r, axis=0)
        print(f"| {variant} | {g:.1f} | {y:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How well the fit's starting point recovers the SLAM translation scale, and what the scale error costs.

    python benchmarks/scale_init.py [--clip PATH] [--seeds 0 1 2]
    python benchmarks/scale_init.py --estimators [--seeds 0 1 2]

For each corruption group alone (clean, keypoints, pose, SLAM drift) and for the full emdb-like preset: the ratio
of the estimated to the true scale, and the init's G-MPJPE with the estimated and with the true (oracle) scale.
`--estimators` compares the stance-foot cost on absolute speeds (the estimator before 2026-12-16) with the one
on relative speeds (`fit.start.stance_foot_scale`) on five validation clips that are not benchmark clips, for the
three scenario presets.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np
import torch

from diffopt_core.body.model import load_body
from diffopt_core.eval.clips import load_mocap_clip
from diffopt_core.eval.protocols import g_mpjpe
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import KeypointNoiseConfig, PoseNoiseConfig, SlamConfig, scenario_preset
from diffopt_core.fit import initial_motion
from diffopt_core.fit import start as fit_start

MOCAP = Path(__file__).resolve().parents[1].parent / "shared/data/mocap"
WALK = MOCAP / "bandai/dataset-1/dataset-1_walk_active_001.bvh.gz"
VALIDATION_CLIPS = ("bandai/dataset-1/dataset-1_walk_active_001.bvh.gz", "cmu/asfamc/02/02_01.amc.gz",
                    "bandai/dataset-2/dataset-2_run_active_019.bvh.gz", "bandai/dataset-2/dataset-2_walk_active_003.bvh.gz",
                    "bandai/dataset-2/dataset-2_walk-turn-left_exhausted_008.bvh.gz")
"""Not in `accuracy_clips.py`: choosing the estimator on them leaves the benchmark clips untouched."""


def absolute_speed_scale(feet_rel: torch.Tensor, C: torch.Tensor) -> float:
    """The earlier estimator: Geman-McClure (2 cm/frame) on the slowest foot point's absolute speed."""
    speeds = fit_start.stance_speeds(feet_rel, C)
    if speeds is None:
        return 1.0
    grid, speed = speeds
    slowest = speed.amin(-1)
    return float(grid[(slowest**2 / (slowest**2 + 0.02**2)).sum(1).argmin()])


def compare_estimators(seeds: list[int]) -> None:
    estimators = {"absolute speed (before)": absolute_speed_scale, "relative speed (now)": fit_start.stance_foot_scale}
    print("| preset | estimator | estimated / true scale, mean ± sd | mean abs log error | init G-MPJPE (mm) |")
    print("|---|---|---:|---:|---:|")
    clips = [load_mocap_clip(MOCAP / c) for c in VALIDATION_CLIPS]
    for preset in ("easy", "emdb-like", "hard"):
        cfg = scenario_preset(preset)
        rows: dict[str, list[tuple[float, float]]] = {k: [] for k in estimators}
        for clip in clips:
            frames = min(100, int(clip.joints.shape[0] * 30 / clip.fps) - 1)
            for seed in seeds:
                sc = make_scenario(clip, cfg, seed=seed, num_frames=frames)
                true_s = 1.0 / sc.camera.slam_scale
                for name, estimator in estimators.items():
                    with mock.patch.object(fit_start, "stance_foot_scale", estimator):
                        est = fit_start.prepare_start(sc.bundle, load_body()).slam_scale
                        g = g_mpjpe(initial_motion(sc.bundle).joints_world, sc.truth.joints_world)
                    rows[name].append((est / true_s, g))
        for name, vals in rows.items():
            r, g = np.array(vals).T
            print(f"| {preset} | {name} | {r.mean():.2f} ± {r.std():.2f} | {np.abs(np.log(r)).mean():.3f} | "
                  f"{g.mean():.0f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default=str(WALK))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--estimators", action="store_true", help="compare the two stance-foot scale estimators")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.estimators:
        compare_estimators(args.seeds)
        return
    clip = load_mocap_clip(args.clip)
    base = scenario_preset("emdb-like")
    no_kp = KeypointNoiseConfig(sigma_px_per_1000=0, outlier_rate=0, swap_rate=0, occlusion_rate=0,
                                frame_dropout_rate=0)
    no_pose = PoseNoiseConfig(joint_sigma_deg=0, joint_bias_deg=0, joint_slow_deg=0, root_sigma_deg=0,
                              root_bias_deg=0, root_slow_deg=0, flip_rate=0, shape_sigma=0)
    no_slam = SlamConfig(drift_fraction=0, rot_drift_deg_per_s=0)
    groups = {"clean": replace(base, keypoints=no_kp, pose=no_pose, slam=no_slam),
              "keypoint noise only": replace(base, pose=no_pose, slam=no_slam),
              "pose noise only": replace(base, keypoints=no_kp, slam=no_slam),
              "SLAM drift only": replace(base, keypoints=no_kp, pose=no_pose), "emdb-like": base}
    print("| inputs | seed | estimated / true scale | init G-MPJPE (mm) | with the true scale |")
    print("|---|---:|---:|---:|---:|")
    for name, cfg in groups.items():
        for seed in args.seeds:
            sc = make_scenario(clip, cfg, seed=seed, num_frames=100)
            true_s = 1.0 / sc.camera.slam_scale
            est = fit_start.prepare_start(sc.bundle, load_body()).slam_scale
            gt = sc.truth.joints_world
            g_est = g_mpjpe(initial_motion(sc.bundle).joints_world, gt)
            with mock.patch.object(fit_start, "stance_foot_scale", lambda *_: true_s):
                g_true = g_mpjpe(initial_motion(sc.bundle).joints_world, gt)
            print(f"| {name} | {seed} | {est / true_s:.2f} | {g_est:.0f} | {g_true:.0f} |", flush=True)


if __name__ == "__main__":
    main()

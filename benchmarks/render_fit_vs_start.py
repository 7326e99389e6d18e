"""Why the fit can end behind its own start on rendered video: the start and fit variants, with the error split.

    python benchmarks/render_fit_vs_start.py [--cache runs/render_bench_100] [--preset follow] \
        [--variants start fit no-mdm ...] [--threads 2] [--json OUT.json]

Per cached (clip, camera preset, seed) of `diffopt render-bench` (run it first; this needs no Blender) and per
variant (`VARIANTS`: the body start, or the default fit with FitConfig overrides): the bench's G-MPJPE and
W-MPJPE100; G-MPJPE after the best yaw about the first pelvis (`global_error_sources.errors`: what a perfect
first-frame heading would give); the direction of travel relative to the first frame's heading, recovered minus
true (degrees, + to the body's left), which is the turn the glamr alignment applies to the whole path; and the
pelvis path length against the truth's (these two over the clips that travel, `MIN_PATH_M`). Prints the means
per variant and writes every row to --json as it goes.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from global_error_sources import errors
from render_frontend import cached_videos
from render_heading import travel_from_first_heading_deg
from trajectory_variants import path_length

from diffopt_core.body.model import load_body
from diffopt_core.eval.render_bench import scenario_of
from diffopt_core.eval.score import score_motion
from diffopt_core.fit import fit, fit_preset, initial_motion
from diffopt_core.odometer import load_default_odometer
from diffopt_core.prior import load_default_prior
from diffopt_core.runtime import set_threads

MIN_PATH_M = 1.0
"""Travel direction and path length are averaged only over clips whose true pelvis path is at least this long."""

VARIANTS: dict[str, dict | None] = {
    "start": None,
    "fit": {},
    "no-mdm": {"use_prior": False},
    "orient-anchor-10": {"weights": {"warmup_orient": 10.0}},
    "guidance-anchor-1": {"guidance_root_anchor": 1.0},
    "no-lock": {"foot_lock": "off"},
    "camera-frozen": {"lr_camera": 1e-7, "lr_camera_scale": 1e-7},
    "kp2d-0.1": {"weights": {"keypoints_2d": 0.1}},
    "no-plant": {"plant": {"enabled": False}},
    "lock-vel-0": {"weights": {"contact_velocity": 0.0}},
    "lock-vel-0.01": {"weights": {"contact_velocity": 0.01}},
    "lock-height-0": {"weights": {"contact_height": 0.0, "floor_penetration": 0.0}},
    "lock-legs-only": {"foot_lock_moves_root": "never"},
    "lock-moves-root": {"foot_lock_moves_root": "always"},
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=Path("runs/render_bench_100"))
    ap.add_argument("--preset", default="follow", help="camera preset of the cached videos to use")
    ap.add_argument("--variants", nargs="+", default=["start", "fit"], choices=list(VARIANTS))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    set_threads(args.threads)
    body, odometer, prior = load_body(), load_default_odometer(), load_default_prior()
    rows: list[dict] = []
    for name, truth, camera, bundle in cached_videos(args.cache):
        if f"_{args.preset}_" not in name:
            continue
        scn = scenario_of(truth, camera, bundle, args.preset, 0)
        true_travel = travel_from_first_heading_deg(truth.joints_world, truth.local_rotmats[:, 0])
        for variant in args.variants:
            t0 = time.perf_counter()
            overrides = VARIANTS[variant]
            cfg = fit_preset("default", **(overrides or {}))
            motion = (initial_motion(bundle, cfg, body, odometer=odometer) if overrides is None
                      else fit(bundle, cfg, prior, body=body, odometer=odometer).motion)
            m = score_motion(motion, scn, body, None, False)
            g, g_best = errors(motion.joints_world, motion.local_rotmats[:, 0], truth.joints_world,
                               truth.local_rotmats[:, 0])
            travel = travel_from_first_heading_deg(motion.joints_world, motion.local_rotmats[:, 0])
            rows.append({"video": name, "variant": variant, "g_mpjpe": m["glamr"]["g_mpjpe"],
                         "w_mpjpe100": m["emdb2"]["w_mpjpe100"], "g_one_window": g, "g_best_yaw": g_best,
                         "foot_sliding": m["emdb2"]["foot_sliding"], "skate": m["plausibility"]["foot_skating"],
                         "travel_error_deg": float(np.degrees(np.angle(np.exp(1j * np.radians(travel - true_travel))))),
                         "path_ratio": path_length(motion.joints_world) / max(path_length(truth.joints_world), 1e-6),
                         "true_path_m": path_length(truth.joints_world),
                         "seconds": time.perf_counter() - t0})
            print(json.dumps(rows[-1]), flush=True)
            if args.json:
                args.json.write_text(json.dumps({"args": vars(args) | {"cache": str(args.cache),
                                                                       "json": str(args.json)}, "rows": rows},
                                                indent=1))
    print(f"\n{args.preset}: {len({r['video'] for r in rows})} videos\n")
    keys = ("g_mpjpe", "g_best_yaw", "w_mpjpe100", "foot_sliding", "skate", "travel_error_deg", "path_ratio")
    print("| variant | G-MPJPE | G, best first-frame yaw | W-MPJPE100 | foot sliding | skate | mean abs travel error deg "
          "| path / truth |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for variant in args.variants:
        sel = [r for r in rows if r["variant"] == variant]
        moving = [r for r in sel if r["true_path_m"] >= MIN_PATH_M]
        vals = [np.mean([abs(r[k]) if k == "travel_error_deg" else r[k]
                         for r in (moving if k in ("travel_error_deg", "path_ratio") else sel)]) for k in keys]
        print(f"| {variant} | " + " | ".join(f"{v:.2f}" if k == "path_ratio" else f"{v:.1f}"
                                              for k, v in zip(keys, vals, strict=True)) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Which SLAM scale the start should take: the stance foot's, the body odometer's, or the blend of the two.

    python benchmarks/scale_sources.py [--clip-set validation|wide] [--seeds 0 1 2] [--json OUT.json]

For every clip of `trajectory_variants.py` (VALIDATION_CLIPS, or its 50-clip `wide_clips()`; none is a benchmark
clip), its most dynamic 100 frames, emdb-like, the start alone (no fit): the stance-foot scale
(`fit.start.stance_foot_scale`), the body's (`fit.body_path.body_scale`: the scale under which the camera moves the
person as the odometer says), the one the start used (`FitStart.slam_scale`) and the truth, with the odometer's
mean speed (on the bundle's poses and on the clean truth) and the true one. Prints the mean and median
|log(estimate / truth)| per estimator, for walks (true speed under 1.8 m/s) and runs, other blends of the two,
and the odometer's speed against the truth.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from unittest import mock

import numpy as np
import torch

from trajectory_variants import MOCAP, VALIDATION_CLIPS, wide_clips

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from diffopt_core.body.model import load_body  # noqa: E402
from diffopt_core.eval.clips import load_mocap_clip, segments  # noqa: E402
from diffopt_core.eval.scenario import make_scenario  # noqa: E402
from diffopt_core.eval.scenario_config import scenario_preset  # noqa: E402
from diffopt_core.fit import body_path, start  # noqa: E402
from diffopt_core.odometer import load_default_odometer  # noqa: E402
from diffopt_core.runtime import set_threads  # noqa: E402

RUN_SPEED_MS = 1.8


def scenario_row(scn, body, odometer) -> dict:  # noqa: ANN001 (Scenario, CanonicalBody, BodyOdometer)
    """The start's scale estimates for one scenario, recorded from inside `prepare_start`."""
    seen: dict = {}
    true = 1.0 / scn.camera.slam_scale
    stance, from_body = start.stance_foot_scale, start.body_scale

    def record_stance(*args):  # noqa: ANN002, ANN202
        seen["stance_foot"] = stance(*args)
        return seen["stance_foot"]

    def record_body(rel, C, v, trust, fps, cfg):  # noqa: ANN001, ANN202
        seen["body"] = from_body(rel, C, v, trust, fps, cfg)
        seen["odometer_speed"] = body_path.mean_speed(np.cumsum(v / fps, axis=0), fps, 1.0)
        seen["true_speed"] = body_path.mean_speed(rel + true * C, fps, 1.0)
        return seen["body"]

    with mock.patch.object(start, "stance_foot_scale", record_stance), \
            mock.patch.object(start, "body_scale", record_body):
        used = start.prepare_start(scn.bundle, body, odometer).slam_scale
    joints = scn.truth.joints_world
    clean = odometer.predict(torch.as_tensor(joints - joints[:, :1], dtype=torch.float32), scn.bundle.fps)
    v_clean = clean.velocity_world.double().numpy()
    seen["odometer_speed_clean"] = body_path.mean_speed(np.cumsum(v_clean / scn.bundle.fps, axis=0),
                                                        scn.bundle.fps, 1.0)
    return {"true": true, "used": used, **seen}


def summarise(rows: list[dict]) -> None:
    print("| estimator | scenarios | mean abs log error | median | walks (mean) | runs (mean) |")
    print("|---|---:|---:|---:|---:|---:|")
    run = np.array([r["true_speed"] >= RUN_SPEED_MS for r in rows])
    truth = np.log([r["true"] for r in rows])
    log_of = {key: np.log(np.array([np.nan if r.get(key) is None else r[key] for r in rows], dtype=float))
              for key in ("stance_foot", "body", "used")}
    for key, name in (("stance_foot", "stance foot"), ("body", "body (odometer)"), ("used", "the start's")):
        err = np.abs(log_of[key] - truth)
        print(f"| {name} | {int((~np.isnan(err)).sum())} | {np.nanmean(err):.3f} | {np.nanmedian(err):.3f} | "
              f"{np.nanmean(err[~run]):.3f} | {np.nanmean(err[run]):.3f} |")
    stance_log, body_log = log_of["stance_foot"], log_of["body"]
    has = ~np.isnan(body_log)
    corr = np.corrcoef((stance_log - truth)[has], (body_log - truth)[has])[0, 1]
    print(f"\ncorrelation of the two log errors: {corr:.2f}")
    print("\nOther blends, log(s) = w log(body) + (1 - w) log(stance foot) where the odometer reads under the threshold"
          " (mean abs log error):\n\n| threshold (m/s) | w 0.5 | w 0.7 | w 0.85 | w 1 |\n|---|---:|---:|---:|---:|")
    odometer_speed = np.array([r["odometer_speed"] for r in rows])
    for threshold in (1.2, 1.4, 1.6, 1.8, 2.5, np.inf):
        cells = []
        for w in (0.5, 0.7, 0.85, 1.0):
            blend = np.where(has & (odometer_speed < threshold), w * np.nan_to_num(body_log) + (1 - w) * stance_log,
                             stance_log)
            cells.append(f"{np.mean(np.abs(blend - truth)):.3f}")
        print(f"| {threshold} | " + " | ".join(cells) + " |")
    print("\n| true speed (m/s) | scenarios | odometer speed / true, on the bundle's poses (median) | on the clean truth |"
          "\n|---|---:|---:|---:|")
    speed = np.array([r["true_speed"] for r in rows])
    ratio = np.array([r["odometer_speed"] / max(r["true_speed"], 1e-9) for r in rows])
    ratio_clean = np.array([r["odometer_speed_clean"] / max(r["true_speed"], 1e-9) for r in rows])
    for lo, hi in ((0.0, 0.8), (0.8, 1.4), (1.4, 1.8), (1.8, 2.5), (2.5, 9.0)):
        sel = (speed >= lo) & (speed < hi)
        if sel.any():
            print(f"| {lo:.1f}-{hi:.1f} | {int(sel.sum())} | {np.median(ratio[sel]):.2f} | "
                  f"{np.median(ratio_clean[sel]):.2f} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clip-set", choices=("validation", "wide"), default="validation")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    set_threads(2)
    body, odometer, cfg = load_body(), load_default_odometer(), scenario_preset("emdb-like")
    rows: list[dict] = []
    for name in VALIDATION_CLIPS if args.clip_set == "validation" else wide_clips():
        seg = segments(load_mocap_clip(MOCAP / name), cfg.fps, "trimmed")[0]
        for seed in args.seeds:
            scn = make_scenario(seg.clip, cfg, seed, seg.start, seg.length, body)
            rows.append({"clip": name, "seed": seed, **scenario_row(scn, body, odometer)})
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    print(f"{args.clip_set} clips x seeds {args.seeds}, emdb-like, the start alone\n")
    summarise(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

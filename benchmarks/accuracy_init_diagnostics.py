"""How far the fit's starting point is from the truth in the two global quantities no stage re-estimates.

    python benchmarks/accuracy_init_diagnostics.py [--seeds 0] [--summary]

Per benchmark segment (emdb-like): the SLAM scale recovery (drawn SLAM scale x the init's estimated scale; 1.0 is
exact), the gravity error of the init (angle between the estimated and the true up direction in the SLAM world),
and the init's pelvis path length over the true one (per-frame depth noise makes it longer). `--summary` prints,
per protocol, the mean ± sd of these for the SLAM-scale estimator in use and for the earlier absolute-speed one
(`scale_init.absolute_speed_scale`).
"""

from __future__ import annotations

import argparse
import sys

from unittest import mock

import numpy as np

from accuracy_clips import TRIMMED_CLIPS, UNTRIMMED_CLIPS, paths
from diffopt_core.body.model import load_body
from diffopt_core.eval.camera_path import path_length
from diffopt_core.eval.clips import load_mocap_clip, segments
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import scenario_preset
from diffopt_core.fit import initial_motion
from diffopt_core.fit import start as fit_start
from diffopt_core.fit.start import prepare_start
from scale_init import absolute_speed_scale


def diagnose(clip, seg, seed: int, cfg, body) -> tuple[str, float, float, float]:  # noqa: ANN001
    """(segment name, scale recovery, up error in degrees, path ratio) of one scenario's start."""
    s = make_scenario(clip, cfg, seed, seg.start, seg.length, body)
    start = prepare_start(s.bundle, body)
    up_true = s.camera.R[0] @ np.array([0.0, 1.0, 0.0])
    cos = float(np.clip(up_true @ start.up_in_bundle.numpy(), -1.0, 1.0))
    pred = initial_motion(s.bundle).joints_world[:, 0]
    ratio = path_length(pred) / path_length(s.truth.joints_world[:, 0])
    return s.name, start.slam_scale * s.camera.slam_scale, float(np.degrees(np.arccos(cos))), ratio


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--summary", action="store_true", help="mean ± sd per protocol, both scale estimators")
    args = ap.parse_args()
    cfg, body = scenario_preset("emdb-like"), load_body()
    estimators = {"relative speed (now)": fit_start.stance_foot_scale}
    if args.summary:
        estimators["absolute speed (before)"] = absolute_speed_scale
        print("| protocol | scale estimator | runs | scale recovery | mean abs log scale error | up error, deg | "
              "path pred / true |")
        print("|---|---|---:|---:|---:|---:|---:|")
    else:
        print("| segment | seed | scale recovery | up error, deg | path pred / true |")
        print("|---|---|---|---|---|")
    for protocol, names in (("trimmed", TRIMMED_CLIPS), ("untrimmed", UNTRIMMED_CLIPS)):
        clips = [load_mocap_clip(p) for p in paths(names)]
        for label, estimator in estimators.items():
            rows = []
            with mock.patch.object(fit_start, "stance_foot_scale", estimator):
                for clip in clips:
                    for seg in segments(clip, cfg.fps, protocol):
                        for seed in args.seeds:
                            rows.append(diagnose(clip, seg, seed, cfg, body))
                            if not args.summary:
                                name, rec, up, ratio = rows[-1]
                                print(f"| {name.rsplit('/', 1)[-1]} | {seed} | {rec:.2f} | {up:.1f} | {ratio:.2f} |")
            if args.summary:
                rec, up, ratio = (np.array([r[i] for r in rows]) for i in (1, 2, 3))
                print(f"| {protocol} | {label} | {len(rows)} | {rec.mean():.2f} ± {rec.std():.2f} | "
                      f"{np.abs(np.log(rec)).mean():.3f} | {up.mean():.1f} ± {up.std():.1f} | "
                      f"{ratio.mean():.2f} ± {ratio.std():.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

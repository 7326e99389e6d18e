"""How far the fit's starting point is from the truth in the two global quantities no stage re-estimates.

    python benchmarks/accuracy_init_diagnostics.py [--seeds 0]

Per benchmark segment (emdb-like): the SLAM scale recovery (drawn SLAM scale x the init's estimated scale; 1.0 is
exact), the gravity error of the init (angle between the estimated and the true up direction in the SLAM world),
and the init's pelvis path length over the true one (per-frame depth noise makes it longer).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from accuracy_clips import TRIMMED_CLIPS, UNTRIMMED_CLIPS, paths
from diffopt_core.body.model import load_body
from diffopt_core.eval.camera_path import path_length
from diffopt_core.eval.clips import load_mocap_clip, segments
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import scenario_preset
from diffopt_core.fit import initial_motion
from diffopt_core.fit.init import prepare_start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    args = ap.parse_args()
    cfg, body = scenario_preset("emdb-like"), load_body()
    print("| segment | seed | scale recovery | up error, deg | path pred / true |")
    print("|---|---|---|---|---|")
    for protocol, names in (("trimmed", TRIMMED_CLIPS), ("untrimmed", UNTRIMMED_CLIPS)):
        for path in paths(names):
            clip = load_mocap_clip(path)
            for seg in segments(clip, cfg.fps, protocol):
                for seed in args.seeds:
                    s = make_scenario(clip, cfg, seed, seg.start, seg.length, body)
                    start = prepare_start(s.bundle, body)
                    up_true = s.camera.R[0] @ np.array([0.0, 1.0, 0.0])
                    cos = float(np.clip(up_true @ start.up_in_bundle.numpy(), -1.0, 1.0))
                    pred = initial_motion(s.bundle).joints_world[:, 0]
                    ratio = path_length(pred) / path_length(s.truth.joints_world[:, 0])
                    print(f"| {s.name.rsplit('/', 1)[-1]} | {seed} | {start.slam_scale * s.camera.slam_scale:.2f} | "
                          f"{np.degrees(np.arccos(cos)):.1f} | {ratio:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

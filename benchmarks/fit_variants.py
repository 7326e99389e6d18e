"""Compare fit configurations on emdb-like scenarios of held-out clips: MPJPE, G-MPJPE (glamr), WA-MPJPE100 (mm).

    python benchmarks/fit_variants.py --variants '[{"use_prior": false}, {}]' \
        --clips ../shared/data/mocap/bandai/dataset-2/dataset-2_walk_active_003.bvh.gz --seeds 10 11 [--frames 100]

Each variant is a dict of `fit_preset` overrides (plus an optional "preset" key, default "fast"); `init` (the
bundle's own poses with the heuristic translation) is always included. Prints one line per scenario and the means.
Used for the design choices recorded in docs/benchmarks.md ("Fit design choices").
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from diffopt_core.eval.clips import load_mocap_clip
from diffopt_core.eval.metrics import mpjpe
from diffopt_core.eval.protocols import g_mpjpe, wa_mpjpe100
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import scenario_preset
from diffopt_core.fit import fit, fit_preset, initial_motion
from diffopt_core.prior import load_default_prior
from diffopt_core.runtime import set_threads


def scores(joints: np.ndarray, gt: np.ndarray) -> list[float]:
    return [mpjpe(joints, gt), g_mpjpe(joints, gt), wa_mpjpe100(joints, gt)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", required=True, help="JSON list of override dicts")
    ap.add_argument("--clips", nargs="+", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--preset", default="emdb-like", help="scenario preset")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    set_threads(args.threads)
    variants = json.loads(args.variants)
    prior = load_default_prior()
    results: dict[str, list[list[float]]] = {"init": [], **{json.dumps(v): [] for v in variants}}
    for path in args.clips:
        clip = load_mocap_clip(path)
        for seed in args.seeds:
            sc = make_scenario(clip, scenario_preset(args.preset), seed=seed, num_frames=args.frames)
            gt = sc.truth.joints_world
            results["init"].append(scores(initial_motion(sc.bundle).joints_world, gt))
            for v in variants:
                ov = dict(v)
                cfg = fit_preset(ov.pop("preset", "fast"), **ov)
                results[json.dumps(v)].append(scores(fit(sc.bundle, cfg, prior).motion.joints_world, gt))
            print(sc.name, seed, {k: [round(x) for x in r[-1]] for k, r in results.items()}, flush=True)
    print(f"mean over {len(results['init'])} scenarios (prior: {getattr(prior, 'name', None)}): MPJPE / G-MPJPE / WA-MPJPE100 mm")
    for k, r in results.items():
        print(f"| {k} | " + " | ".join(f"{x:.0f}" for x in np.mean(r, 0)) + " |")


if __name__ == "__main__":
    main()

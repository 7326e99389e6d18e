"""Measure the generated inputs of every scenario preset on the benchmark clips and print a Markdown table.

    python benchmarks/accuracy_inputs.py [--seeds 0 1 2]
    python benchmarks/accuracy_inputs.py --config     # the presets' parameters instead

Each figure is the mean over the trimmed segments of `accuracy_clips.INPUT_CLIPS` and the seeds (see
`diffopt_core/eval/inputs.py` for the definitions).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from accuracy_clips import INPUT_CLIPS, paths
from diffopt_core.eval.clips import load_mocap_clip, segments
from diffopt_core.eval.inputs import FIGURES, measure_inputs
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import PRESETS


def print_config() -> None:
    """One row per corruption parameter, one column per preset."""
    print("| parameter | " + " | ".join(PRESETS) + " |")
    print("|---|" + "---|" * len(PRESETS))
    for group in ("camera", "keypoints", "pose", "slam"):
        for f in dataclasses.fields(getattr(PRESETS["emdb-like"], group)):
            vals = [getattr(getattr(c, group), f.name) for c in PRESETS.values()]
            print(f"| {group}.{f.name} | " + " | ".join(str(v) for v in vals) + " |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--config", action="store_true", help="print the presets' parameters")
    args = ap.parse_args()
    if args.config:
        print_config()
        return 0
    clips = [load_mocap_clip(p) for p in paths(INPUT_CLIPS)]
    table: dict[str, dict[str, float]] = {}
    for name, cfg in PRESETS.items():
        rows = [measure_inputs(make_scenario(seg.clip, cfg, seed, seg.start, seg.length))
                for c in clips for seg in segments(c, cfg.fps, "trimmed") for seed in args.seeds]
        table[name] = {k: float(np.nanmean([r[k] for r in rows])) for k in FIGURES}
    print("| figure | " + " | ".join(PRESETS) + " |")
    print("|---|" + "---|" * len(PRESETS))
    for k in FIGURES:
        print(f"| {k} | " + " | ".join(f"{table[p][k]:.2f}" for p in PRESETS) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

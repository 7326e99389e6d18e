"""Pair two methods run by `diffopt bench --json` in different files, by (segment, seed), and say which is better.

    python benchmarks/paired_methods.py --a 'benchmarks/results/trimmed_prior30k_no-mdm_[ab].json' no-mdm \
        --b 'benchmarks/results/trimmed_prior_feet_sds_0.3_diffopt_[ab].json' diffopt

Each side is a glob of JSON files (a benchmark split over processes) and the method to take from them. Prints, for
the headline metrics, both means over the shared runs, B's change against A, and on how many runs B is lower; then
G-MPJPE per seed, the unit of #12's "in at least 2 of 3 paired runs".
"""

from __future__ import annotations

import argparse
import glob
from collections import defaultdict

import numpy as np

from accuracy_compare import _runs
from diffopt_core.eval.bench import RunRecord
from diffopt_core.eval.tables import run_metric

METRICS = (("G-MPJPE", "glamr", "g_mpjpe"), ("W-MPJPE100", "emdb2", "w_mpjpe100"), ("MPJPE", "local", "mpjpe"),
           ("FS", "emdb2", "foot_sliding"), ("Jitter", "emdb2", "jitter_10ms3"))


def runs_of(pattern: str, method: str) -> dict[tuple[str, int], RunRecord]:
    """The runs of `method` with metrics in the files matching `pattern`, keyed by (segment, seed)."""
    paths = sorted(glob.glob(pattern))
    if not paths:
        raise SystemExit(f"no file matches {pattern}")
    return {(segment, seed): r for path in paths for (segment, seed, m), r in _runs(path).items() if m == method}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", nargs=2, required=True, metavar=("GLOB", "METHOD"))
    ap.add_argument("--b", nargs=2, required=True, metavar=("GLOB", "METHOD"))
    args = ap.parse_args()
    a, b = runs_of(*args.a), runs_of(*args.b)
    shared = sorted(set(a) & set(b))
    if not shared:
        raise SystemExit("the two sides share no (segment, seed) run")
    print(f"{len(shared)} shared runs; A = {args.a[1]}, B = {args.b[1]}\n")
    print("| metric | A | B | B - A | B lower on |\n|---|---:|---:|---:|---:|")
    for label, family, key in METRICS:
        va = np.array([run_metric(a[k], family, key) for k in shared])
        vb = np.array([run_metric(b[k], family, key) for k in shared])
        change = 100 * (vb.mean() - va.mean()) / va.mean()
        print(f"| {label} | {va.mean():.1f} | {vb.mean():.1f} | {vb.mean() - va.mean():+.1f} ({change:+.1f}%) | "
              f"{int((vb < va).sum())} of {len(shared)} |")
    per_seed: dict[int, list[tuple[float, float]]] = defaultdict(list)
    for k in shared:
        per_seed[k[1]].append((run_metric(a[k], "glamr", "g_mpjpe"), run_metric(b[k], "glamr", "g_mpjpe")))
    print("\n| seed | runs | G-MPJPE A | G-MPJPE B | B better |\n|---:|---:|---:|---:|---|")
    for seed, pairs in sorted(per_seed.items()):
        ma, mb = np.mean([p[0] for p in pairs]), np.mean([p[1] for p in pairs])
        print(f"| {seed} | {len(pairs)} | {ma:.1f} | {mb:.1f} | {'yes' if mb < ma else 'no'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How much of the mocap archive a training window of each length can use.

Run: python benchmarks/prior_window_coverage.py --data runs/mocap20.npz
Prints, per window length (frames at 20 fps), the share of clips that hold one window and the share of all
frame-to-frame steps that are window starts.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--windows", type=int, nargs="+", default=[48, 64, 80, 96, 120, 160, 196])
    args = ap.parse_args()
    with np.load(args.data) as z:
        lengths = np.diff(z["clip_offsets"])
    print(f"{len(lengths)} clips, median {np.median(lengths):.0f} frames")
    print("| window | clips usable | window starts / steps |\n|---|---|---|")
    for w in args.windows:
        ok = lengths >= w
        print(f"| {w} | {ok.mean():.0%} | {(lengths[ok] - w + 1).sum() / (lengths - 1).sum():.0%} |")


if __name__ == "__main__":
    main()

"""Sweep SDS settings in the regulariser experiment on held-out clips (how SDSConfig's defaults were chosen).

Run: nice -n 5 python benchmarks/prior_sds_sweep.py --data runs/mocap20.npz --clips 4 --iters 100
Prints a markdown table: MPJPE / acceleration error (mm) to the clean clip after SDS + data term, per setting.
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import replace

import torch

from diffopt_core.prior.checkpoint import load_checkpoint
from diffopt_core.prior.evaluate import held_out_clips, windows_of
from diffopt_core.prior.regularise import CorruptionConfig, RegulariseConfig, experiment
from diffopt_core.prior.sds import DEFAULT_CHECKPOINT, DiffusionPrior, SDSConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    ap.add_argument("--clips", type=int, default=4)
    ap.add_argument("--frames", type=int, default=160)
    ap.add_argument("--iters", type=int, default=100)
    ap.add_argument("--t-ranges", nargs="+", default=["20:200", "50:400", "100:700"])
    ap.add_argument("--weights", nargs="+", type=float, default=[0.3, 1.0, 3.0])
    ap.add_argument("--weightings", nargs="+", default=["constant"])
    ap.add_argument("--ddim-steps", nargs="+", type=int, default=[1])
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_checkpoint(args.checkpoint)
    clips = windows_of(held_out_clips(model, args.data), args.frames, args.clips, seed=1)
    base = RegulariseConfig(iters=args.iters)
    print(f"{args.clips} held-out windows of {args.frames} frames, {args.iters} Adam iterations, "
          f"corruption {CorruptionConfig()}")
    print("| t range | weighting | DDIM steps | SDS weight | MPJPE mm (corrupted -> SDS) | accel mm (corrupted -> SDS) |")
    print("|---|---|---|---|---|---|")
    for tr, wt, n, w in itertools.product(args.t_ranges, args.weightings, args.ddim_steps, args.weights):
        lo, hi = (int(v) for v in tr.split(":"))
        prior = DiffusionPrior(model, SDSConfig(t_min=lo, t_max=hi, weighting=wt, ddim_steps=n))
        r = experiment(clips, prior, 20.0, CorruptionConfig(), replace(base, sds_weight=w))
        print(f"| {lo}-{hi} | {wt} | {n} | {w} | {r['corrupted_mpjpe_mm']:.1f} -> {r['sds_mpjpe_mm']:.1f} | "
              f"{r['corrupted_accel_mm']:.1f} -> {r['sds_accel_mm']:.1f} |", flush=True)
    print(f"Gaussian smoothing (sigma 2 frames) baseline: MPJPE {r['smooth_mpjpe_mm']:.1f} mm, "
          f"accel {r['smooth_accel_mm']:.1f} mm")


if __name__ == "__main__":
    main()

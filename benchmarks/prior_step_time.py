"""Training-step and single-window forward time of denoiser candidates on this CPU.

Run: nice -n 5 python benchmarks/prior_step_time.py --threads 2 --steps 5   (or --compare-threads)
Prints one markdown table row per candidate (the model card's size comparison).
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from diffopt_core.prior.denoiser import Denoiser, DenoiserConfig, parameter_count
from diffopt_core.prior.diffusion import Diffusion

CANDIDATES = [  # (layers, width, window)
    (4, 256, 196), (4, 256, 120), (4, 256, 64), (4, 192, 120), (4, 128, 120), (4, 128, 196), (6, 192, 120),
    (2, 256, 120),
]


def time_candidate(layers: int, width: int, window: int, batch: int, steps: int) -> tuple[int, float, float]:
    torch.manual_seed(0)
    model = Denoiser(DenoiserConfig(layers=layers, width=width, max_frames=max(window, 196)))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    diffusion = Diffusion()
    x0 = torch.randn(batch, window, 137)

    def step() -> None:
        t = torch.randint(0, 1000, (batch,))
        loss = (model(diffusion.q_sample(x0, t, torch.randn_like(x0)), t) - x0).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    train_s = (time.perf_counter() - t0) / steps
    model.eval()
    with torch.no_grad():
        one = x0[:1]
        model(one, torch.tensor([10]))
        t0 = time.perf_counter()
        for _ in range(10):
            model(one, torch.tensor([10]))
        fwd_ms = (time.perf_counter() - t0) / 10 * 1000
    return parameter_count(model), train_s, fwd_ms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--compare-threads", action="store_true",
                    help="time the shipped size (4 x 192, window 64) with 1 and 2 threads, alternating, twice")
    args = ap.parse_args()
    if args.compare_threads:
        print(f"load average at start: {os.getloadavg()[0]:.2f}")
        for threads in (1, 2, 1, 2):
            torch.set_num_threads(threads)
            _, s, _ = time_candidate(4, 192, 64, args.batch, args.steps)
            print(f"4 x 192, window 64, threads={threads}: {s:.3f} s per training step", flush=True)
        print(f"load average at end: {os.getloadavg()[0]:.2f}")
        return
    torch.set_num_threads(args.threads)
    print(f"threads={args.threads} batch={args.batch} load average at start: {os.getloadavg()[0]:.2f}")
    print("| layers x width | window | params | train step (s) | frames/s trained | 1-window forward (ms) |")
    print("|---|---|---|---|---|---|")
    for layers, width, window in CANDIDATES:
        n, s, f = time_candidate(layers, width, window, args.batch, args.steps)
        print(f"| {layers} x {width} | {window} | {n / 1e6:.2f}M | {s:.3f} | {args.batch * window / s:,.0f} | {f:.1f} |",
              flush=True)
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

"""`diffopt odometer train|eval`: train the body odometer on the mocap archive, score it on held-out clips."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from diffopt_core.odometer.model import DEFAULT_CHECKPOINT


def _train(args: argparse.Namespace) -> int:
    from diffopt_core.odometer.train import TrainConfig, train

    cfg = TrainConfig(steps=args.steps, minutes=args.minutes, batch=args.batch, window=args.window, lr=args.lr,
                      width=args.width, blocks=args.blocks, seed=args.seed, device=args.device, threads=args.threads)
    command = "diffopt odometer " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "diffopt odometer train"
    train(args.data, args.out, cfg, resume=args.resume, command=command,
          log=lambda s: print(s, file=sys.stderr, flush=True))
    print(Path(args.out) / "odometer.pt")
    return 0


def _eval(args: argparse.Namespace) -> int:
    import numpy as np

    from diffopt_core.odometer.data import build_arrays
    from diffopt_core.odometer.evaluate import evaluate
    from diffopt_core.odometer.model import load_odometer
    from diffopt_core.odometer.train import VAL_FRACTION
    from diffopt_core.prior.dataset import load_clips, split_clips

    model = load_odometer(args.checkpoint)
    train_clips, held = split_clips(load_clips(args.data), VAL_FRACTION)
    results = {}
    for seed in args.seeds:
        val = build_arrays(held, (args.noise,), mirror=False, seed=1000 + seed)
        ref = build_arrays(train_clips[::10], (None,), mirror=True, seed=0).targets
        results[str(seed)] = evaluate(model, val, ref)
    mean = {m: {k: float(np.mean([results[s][m][k] for s in results])) for k in results[next(iter(results))][m]}
            for m in ("odometer", "constant-velocity")}
    doc = {"checkpoint": str(args.checkpoint), "noise": args.noise, "seeds": args.seeds,
           "held_out_clips": len(held), "mean": mean, "per_seed": results}
    print(json.dumps(doc, indent=2))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("odometer", help="train / evaluate the body odometer (contacts, root velocity)")
    sub = parser.add_subparsers(dest="odometer_command", metavar="ACTION", required=True)
    t = sub.add_parser("train", help="train on the mocap archive (resumable)")
    t.add_argument("--data", default="runs/mocap20_canonical.npz",
                   help="archive written by `diffopt mocap build --proportions canonical` (the fit's skeleton)")
    t.add_argument("--out", default="runs/odometer", help="run directory (data cache, state, checkpoint)")
    t.add_argument("--steps", type=int, default=3000)
    t.add_argument("--minutes", type=float, default=None, help="stop after this wall time")
    t.add_argument("--batch", type=int, default=32)
    t.add_argument("--window", type=int, default=96, help="frames at 20 fps per training window")
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--width", type=int, default=128)
    t.add_argument("--blocks", type=int, default=4)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--device", default="cpu", help="cpu or cuda")
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--resume", default=None, help="state.pt of an earlier run: continue it")
    t.set_defaults(func=_train)
    e = sub.add_parser("eval", help="held-out contact F1, root speed and heading-rate error vs a constant-velocity "
                                    "baseline")
    e.add_argument("checkpoint", nargs="?", default=str(DEFAULT_CHECKPOINT))
    e.add_argument("--data", default="runs/mocap20_canonical.npz")
    e.add_argument("--noise", default="emdb-like", help="benchmark noise preset applied to the held-out poses")
    e.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    e.set_defaults(func=_eval)

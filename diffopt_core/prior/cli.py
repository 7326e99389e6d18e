"""`diffopt prior train | sample | eval`: train the motion prior, draw samples, compute the model card's numbers."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path


from diffopt_core.prior.checkpoint import load_checkpoint
from diffopt_core.prior.denoiser import DenoiserConfig
from diffopt_core.prior.regularise import CorruptionConfig, RegulariseConfig
from diffopt_core.prior.sds import DEFAULT_CHECKPOINT, SDSConfig
from diffopt_core.runtime import set_threads


def _train(args: argparse.Namespace) -> int:
    from diffopt_core.prior.train import TrainConfig, train
    cfg = TrainConfig(steps=args.steps, minutes=args.minutes, stop_after=args.stop_after, batch=args.batch,
                      window=args.window, lr=args.lr, seed=args.seed, threads=args.threads, device=args.device,
                      foot_weight=args.foot_weight, foot_frames=args.foot_frames,
                      snapshot_every=args.snapshot_every,
                      groups=tuple(args.groups) if args.groups else None,
                      denoiser=DenoiserConfig(width=args.width, layers=args.layers, heads=args.heads,
                                              max_frames=max(196, args.window)))
    command = _command_line("train", args, ("data", "out", "steps", "minutes", "seed", "groups", "batch", "window",
                                            "lr", "width", "layers", "heads", "threads", "device", "resume", "stop_after",
                                            "snapshot_every", "foot_weight", "foot_frames", "init"))
    meta = train(args.data, args.out, cfg, command=command, progress=not args.quiet, resume=args.resume,
                 init=args.init)
    print(json.dumps({k: meta[k] for k in ("steps", "wall_s", "val_untrained", "val_ema")}, indent=1))
    print(f"wrote {Path(args.out) / 'prior.pt'}")
    return 0


def _command_line(action: str, args: argparse.Namespace, keys: tuple[str, ...]) -> str:
    """The equivalent `diffopt prior ACTION ...` command, with every option spelled out."""
    parts = ["diffopt", "prior", action]
    for k in keys:
        v = getattr(args, k)
        if v is None or v is False:
            continue
        parts.append("--" + k.replace("_", "-"))
        if isinstance(v, (list, tuple)):
            parts.extend(shlex.quote(str(x)) for x in v)
        elif v is not True:
            parts.append(shlex.quote(str(v)))
    return " ".join(parts)


def _load(path: str | None):
    p = Path(path) if path else DEFAULT_CHECKPOINT
    return load_checkpoint(p)


def _sample(args: argparse.Namespace) -> int:
    from diffopt_core.prior.sample import sample_motions, save_samples
    set_threads(args.threads)
    model = _load(args.checkpoint)
    joints = sample_motions(model, args.num, args.frames, args.ddim_steps, args.seed)
    save_samples(args.out, joints, args.ddim_steps, args.seed, "diffopt-prior")
    print(f"wrote {args.num} samples of {args.frames} frames at 20 fps to {args.out}")
    if args.bvh:
        from diffopt_core.prior.export import samples_to_bvh
        for path in samples_to_bvh(joints, Path(args.out).with_suffix("")):
            print(f"wrote {path}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from diffopt_core.prior import evaluate as ev
    set_threads(args.threads)
    model = _load(args.checkpoint)
    clips = ev.held_out_clips(model, args.data)
    report: dict = {"checkpoint": str(args.checkpoint or DEFAULT_CHECKPOINT), "held_out_clips": len(clips),
                    "command": _command_line("eval", args, tuple(k for k in vars(args) if k not in
                                                                 ("func", "command", "prior_command")))}
    t0 = time.monotonic()
    if "val" in args.parts:
        report["val"] = ev.val_report(model, clips, args.window)
    if "samples" in args.parts:
        report["samples"] = ev.sample_report(model, clips, args.num, args.frames, args.ddim_steps)
    if "regulariser" in args.parts:
        sds = SDSConfig(t_min=args.t_min, t_max=args.t_max, window=args.sds_window, windows_per_step=args.windows,
                        weighting=args.weighting)
        reg = replace(RegulariseConfig(), iters=args.iters, sds_weight=args.sds_weight)
        corruption = CorruptionConfig(joint_noise=args.joint_noise, jitter=args.jitter, drift=args.drift)
        report["regulariser"] = ev.regulariser_report(model, clips, args.reg_clips, args.reg_frames, sds, reg,
                                                      args.multi_steps, corruption)
    report["wall_s"] = round(time.monotonic() - t0, 1)
    text = json.dumps(report, indent=1, default=str)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    print(text)
    return 0


def _positive(kind):
    def parse(s: str):
        v = kind(s)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {s}")
        return v
    return parse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("prior", help="train, sample and evaluate the motion diffusion prior")
    sub = p.add_subparsers(dest="prior_command", metavar="ACTION", required=True)

    t = sub.add_parser("train", help="train the prior on a 20 fps canonical-joint archive")
    t.add_argument("--data", required=True, help="archive with joints/clip_offsets/clip_names/clip_groups/fps")
    t.add_argument("--out", required=True, help="output folder (prior.pt, history.json, loss_curve.png)")
    t.add_argument("--steps", type=_positive(int), default=100_000)
    t.add_argument("--minutes", type=_positive(float), default=None, help="wall-clock limit")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--groups", nargs="+", choices=("bandai", "cmu"), default=None,
                   help="data groups (default all); `--groups cmu` gives a permissively licensed prior")
    t.add_argument("--batch", type=_positive(int), default=32)
    t.add_argument("--window", type=_positive(int), default=64, help="training window, frames at 20 fps")
    t.add_argument("--lr", type=_positive(float), default=4e-4)
    t.add_argument("--width", type=_positive(int), default=192)
    t.add_argument("--layers", type=_positive(int), default=4)
    t.add_argument("--heads", type=_positive(int), default=4)
    t.add_argument("--threads", type=_positive(int), default=1,
                   help="torch threads (1 is faster than 2 on a shared 2-core machine)")
    t.add_argument("--stop-after", type=_positive(int), default=None, metavar="N",
                   help="run N steps now, of a schedule over --steps (continue later with --resume)")
    t.add_argument("--snapshot-every", type=_positive(int), default=None, metavar="N",
                   help="also keep the EMA weights every N steps as prior_stepN.pt")
    t.add_argument("--device", default="cpu", help="torch device of the training step, e.g. cuda")
    t.add_argument("--resume", default=None, metavar="STATE",
                   help="continue the run whose state.pt this is (same data and size; --steps is the new total)")
    t.add_argument("--init", default=None, metavar="CKPT",
                   help="start a new run (optimiser, schedule) from this prior checkpoint's weights: a fine-tune")
    t.add_argument("--foot-weight", type=float, default=0.0,
                   help="weight of the decoded foot-step term beside the x0-MSE (0: off; prior_feet.pt: 0.03)")
    t.add_argument("--foot-frames", choices=("all", "planted"), default="all",
                   help="frames the foot-step term counts: all, or the data's planted ones (contact-weighted)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_train)

    s = sub.add_parser("sample", help="draw unconditional motions from the prior")
    s.add_argument("--frames", type=_positive(int), default=196, help="frames at 20 fps; longer than the model's window "
                   "= chained windows")
    s.add_argument("--num", type=_positive(int), default=1)
    s.add_argument("--out", required=True, help="output .npz")
    s.add_argument("--ddim-steps", type=_positive(int), default=50)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--checkpoint", default=None, help="default: the shipped checkpoint")
    s.add_argument("--bvh", action="store_true", help="also write one BVH per sample beside the NPZ")
    s.add_argument("--threads", type=_positive(int), default=2)
    s.set_defaults(func=_sample)

    e = sub.add_parser("eval", help="validation loss, sample statistics and the regulariser experiment")
    e.add_argument("--data", required=True, help="the archive the checkpoint was trained from")
    e.add_argument("--checkpoint", default=None)
    e.add_argument("--parts", nargs="+", choices=("val", "samples", "regulariser"),
                   default=["val", "samples", "regulariser"])
    e.add_argument("--out", default=None, help="write the JSON report here too")
    e.add_argument("--window", type=_positive(int), default=64, help="validation window (frames)")
    e.add_argument("--sds-window", type=_positive(int), default=None, help="default: the training window")
    e.add_argument("--weighting", choices=("constant", "sigma"), default=SDSConfig.weighting)
    e.add_argument("--num", type=_positive(int), default=50, help="samples / real windows for the statistics")
    e.add_argument("--frames", type=_positive(int), default=100, help="frames per sample / real window")
    e.add_argument("--ddim-steps", type=_positive(int), default=50)
    e.add_argument("--reg-clips", type=_positive(int), default=8)
    e.add_argument("--reg-frames", type=_positive(int), default=160)
    e.add_argument("--iters", type=_positive(int), default=150)
    e.add_argument("--sds-weight", type=float, default=1.0)
    e.add_argument("--t-min", type=int, default=SDSConfig.t_min)
    e.add_argument("--t-max", type=int, default=SDSConfig.t_max)
    e.add_argument("--windows", type=_positive(int), default=SDSConfig.windows_per_step)
    e.add_argument("--multi-steps", type=_positive(int), default=4)
    e.add_argument("--joint-noise", type=float, default=CorruptionConfig.joint_noise, help="m")
    e.add_argument("--jitter", type=float, default=CorruptionConfig.jitter, help="m")
    e.add_argument("--drift", type=float, default=CorruptionConfig.drift, help="m per frame")
    e.add_argument("--threads", type=_positive(int), default=2)
    e.set_defaults(func=_eval)


def main(argv: list[str] | None = None) -> int:
    """`python -m diffopt_core.prior.cli ACTION ...`, the same as `diffopt prior ACTION ...`."""
    from diffopt_core.errors import DiffoptError
    parser = argparse.ArgumentParser(prog="diffopt")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["prior", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.func(args) or 0)
    except DiffoptError as exc:
        print(f"diffopt prior: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

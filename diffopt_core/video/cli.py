"""`diffopt track VIDEO --out bundle.npz` and `diffopt run VIDEO --out DIR` (track + fit + export).

`track` writes the bundle, a contact sheet `<out stem>.preview.png` with the keypoints drawn, and prints a JSON
summary (share of frames with a person, mean keypoint confidence, camera static or moving, timings).
`run` calls `diffopt_core.pipeline.run_pipeline`, the same function the service's worker runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from diffopt_core.body.canonical import BODY_MODEL_NAME
from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import (DEFAULT_FOOT_LOCK, DEFAULT_PRESET, DEFAULT_THREADS, EXPORTS, FOOT_LOCK_MODES,
                                  PRESETS, PipelineOptions, parse_exports)


def _add_video_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--start", type=float, default=None, metavar="S", help="first second to use")
    p.add_argument("--end", type=float, default=None, metavar="S", help="last second to use (exclusive)")
    p.add_argument("--fps", type=float, default=None, help="output frame rate (default: the file's)")


def register_track(subparsers: argparse._SubParsersAction) -> None:
    """Add the `track` subcommand."""
    t = subparsers.add_parser("track", help="video -> track bundle (keypoints, initial pose, camera)",
                              description="Track one person in a video (keypoints, initial pose, camera): "
                                          "writes the bundle, a contact sheet <out>.preview.png, and a summary.")
    t.add_argument("video", type=Path)
    t.add_argument("--out", type=Path, required=True, help="bundle path (.npz)")
    _add_video_options(t)
    t.add_argument("--fov", type=float, default=None, metavar="DEG",
                   help="field of view across the longer image side, degrees (default 60)")
    t.add_argument("--intrinsics", type=float, nargs=4, default=None, metavar=("FX", "FY", "CX", "CY"),
                   help="camera intrinsics in pixels; override --fov")
    t.add_argument("--max-side", type=int, default=None, metavar="PX",
                   help="longer side of the frames used for detection/odometry (default 640)")
    t.add_argument("--up", choices=("person", "camera"), default="person", help="world up from the person or camera")
    t.add_argument("--no-preview", action="store_true", help="do not write the contact sheet")
    t.set_defaults(func=_track)


def register_run(subparsers: argparse._SubParsersAction) -> None:
    """Add the `run` subcommand."""
    r = subparsers.add_parser("run", help="video or bundle -> motion.npz, GLB, BVH, report (track + fit + export)",
                              description="Track (for a video), fit and export: the pipeline the service's worker runs.")
    r.add_argument("input", type=Path, help="a video or a track bundle (.npz)")
    r.add_argument("--out", type=Path, required=True, help="output directory")
    _add_video_options(r)
    r.add_argument("--preset", default=DEFAULT_PRESET, choices=PRESETS, help="fit preset")
    r.add_argument("--threads", type=int, default=DEFAULT_THREADS, help="torch threads for the run")
    r.add_argument("--exports", default=None, help=f"comma-separated subset of {','.join(EXPORTS)} (default all)")
    r.add_argument("--foot-lock", default=DEFAULT_FOOT_LOCK, choices=FOOT_LOCK_MODES,
                   help=f"foot contacts from the body odometer in the fit (default {DEFAULT_FOOT_LOCK})")
    r.add_argument("--body", default=BODY_MODEL_NAME, metavar="NAME",
                   help="body model: the shipped one or a name installed by `diffopt body import-smpl`")
    r.set_defaults(func=_run)


def run_options(args: argparse.Namespace) -> PipelineOptions:
    """The job spec of a `diffopt run` command line."""
    return PipelineOptions(preset=args.preset, fps=args.fps, trim_start_s=args.start, trim_end_s=args.end,
                           exports=parse_exports(args.exports), body_model=args.body, foot_lock=args.foot_lock)


def _track(args: argparse.Namespace) -> int:
    from diffopt_core.io.bundle import save_bundle  # noqa: PLC0415
    from diffopt_core.video.decode import DecodeConfig  # noqa: PLC0415
    from diffopt_core.video.gravity import GravityConfig  # noqa: PLC0415
    from diffopt_core.video.contact_sheet import write_contact_sheet  # noqa: PLC0415
    from diffopt_core.video.track import TrackConfig, track_video_detailed  # noqa: PLC0415

    decode = DecodeConfig()
    changes = {k: v for k, v in (("start_s", args.start), ("end_s", args.end), ("fps", args.fps),
                                 ("max_side", args.max_side)) if v is not None}
    decode = dataclasses.replace(decode, **changes)
    config = TrackConfig(decode=decode, gravity=GravityConfig(source=args.up),
                         intrinsics=tuple(args.intrinsics) if args.intrinsics else None,
                         **({"fov_deg": args.fov} if args.fov is not None else {}))
    if args.out.suffix != ".npz":
        raise ConfigError(f"--out {args.out} must end in .npz")
    args.out.parent.mkdir(parents=True, exist_ok=True)

    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\rtrack: frame {done}/{total}", end="", file=sys.stderr, flush=True)

    result = track_video_detailed(args.video, config, on_progress=progress)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    save_bundle(result.bundle, args.out)
    summary = result.summary()
    summary["bundle"] = str(args.out)
    if not args.no_preview:
        sheet = args.out.with_suffix(".preview.png")
        write_contact_sheet(sheet, result.previews)
        summary["preview"] = str(sheet)
    print(json.dumps(summary, indent=2))
    return 0


def _run(args: argparse.Namespace) -> int:
    from diffopt_core.pipeline import PipelineProgress, run_pipeline  # noqa: PLC0415
    from diffopt_core.cli import body_dir_from_env  # noqa: PLC0415
    from diffopt_core.runtime import set_threads  # noqa: PLC0415

    set_threads(args.threads)
    options = run_options(args)

    last = {"stage": "", "fraction": -1.0}

    def progress(p: PipelineProgress) -> None:
        if p.stage != last["stage"] or p.fraction - last["fraction"] >= 0.02:
            last.update(stage=p.stage, fraction=p.fraction)
            print(f"[{p.fraction * 100:5.1f}%] {p.stage} {p.step}/{p.total}", file=sys.stderr, flush=True)

    def warn(report: dict) -> None:
        for w in report.get("warnings", []):
            print(f"warning: {w}", file=sys.stderr, flush=True)

    artifacts = run_pipeline(args.input, args.out, options, on_progress=progress, on_report=warn,
                             body_dir=body_dir_from_env())
    for a in artifacts:
        print(a.path)
    return 0

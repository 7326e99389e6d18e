"""`diffopt track VIDEO --out bundle.npz`: the video front-end alone (`diffopt run` is `diffopt_core.pipeline_cli`).

`track` writes the bundle, a contact sheet `<out stem>.preview.png` with the keypoints drawn, and prints a JSON
summary (share of frames with a person, mean keypoint confidence, camera static or moving, timings).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import HEIGHT_RANGE_M, check_height


def add_video_options(p: argparse.ArgumentParser) -> None:
    """--start, --end and --fps: the part of a video to use and its output frame rate; --height-m: the subject's
    height; --verbose (`track`, `run`)."""
    p.add_argument("--start", type=float, default=None, metavar="S", help="first second to use")
    p.add_argument("--end", type=float, default=None, metavar="S", help="last second to use (exclusive)")
    p.add_argument("--fps", type=float, default=None, help="output frame rate (default: the file's)")
    lo, hi = HEIGHT_RANGE_M
    p.add_argument("--height-m", type=float, default=None, metavar="M",
                   help=f"the subject's height in metres ({lo:g}-{hi:g}), if known; the body's proportions still "
                        "come from the video (default: the whole body from the video's landmarks)")
    p.add_argument("--verbose", action="store_true",
                   help="show the keypoint model's own log output (TFLite, absl, protobuf), silenced by default")


def register_track(subparsers: argparse._SubParsersAction) -> None:
    """Add the `track` subcommand."""
    t = subparsers.add_parser("track", help="video -> track bundle (keypoints, initial pose, camera)",
                              description="Track one person in a video (keypoints, initial pose, camera): "
                                          "writes the bundle, a contact sheet <out>.preview.png, and a summary.")
    t.add_argument("video", type=Path)
    t.add_argument("--out", type=Path, required=True, help="bundle path (.npz)")
    add_video_options(t)
    t.add_argument("--fov", type=float, default=None, metavar="DEG",
                   help="field of view across the longer image side, degrees (default 60)")
    t.add_argument("--intrinsics", type=float, nargs=4, default=None, metavar=("FX", "FY", "CX", "CY"),
                   help="camera intrinsics in pixels; override --fov")
    t.add_argument("--max-side", type=int, default=None, metavar="PX",
                   help="longer side of the frames used for detection/odometry (default 640)")
    t.add_argument("--up", choices=("person", "camera"), default="person", help="world up from the person or camera")
    t.add_argument("--no-preview", action="store_true", help="do not write the contact sheet")
    t.set_defaults(func=_track)


def _track(args: argparse.Namespace) -> int:
    from diffopt_core.cli import ProgressBar, console  # noqa: PLC0415
    from diffopt_core.io.bundle import save_bundle  # noqa: PLC0415
    from diffopt_core.video.decode import DecodeConfig  # noqa: PLC0415
    from diffopt_core.video.gravity import GravityConfig  # noqa: PLC0415
    from diffopt_core.video.contact_sheet import write_contact_sheet  # noqa: PLC0415
    from diffopt_core.video.track import TrackConfig, track_video_detailed  # noqa: PLC0415

    decode = DecodeConfig()
    changes = {k: v for k, v in (("start_s", args.start), ("end_s", args.end), ("fps", args.fps),
                                 ("max_side", args.max_side)) if v is not None}
    decode = dataclasses.replace(decode, **changes)
    check_height(args.height_m)
    config = TrackConfig(decode=decode, gravity=GravityConfig(source=args.up), height_m=args.height_m,
                         intrinsics=tuple(args.intrinsics) if args.intrinsics else None,
                         **({"fov_deg": args.fov} if args.fov is not None else {}))
    if args.out.suffix != ".npz":
        raise ConfigError(f"--out {args.out} must end in .npz")
    args.out.parent.mkdir(parents=True, exist_ok=True)

    with console(args.verbose):
        bar = ProgressBar()
        try:
            result = track_video_detailed(args.video, config,
                                          on_progress=lambda done, total: bar.update("track", done / total, done, total))
        finally:
            bar.close()
    save_bundle(result.bundle, args.out)
    summary = result.summary()
    summary["bundle"] = str(args.out)
    if not args.no_preview:
        sheet = args.out.with_suffix(".preview.png")
        write_contact_sheet(sheet, result.previews)
        summary["preview"] = str(sheet)
    print(json.dumps(summary, indent=2))
    return 0

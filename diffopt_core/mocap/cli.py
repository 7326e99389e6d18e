"""`diffopt mocap build`: the 20 fps canonical-joint training archive from ../shared/data/mocap."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from diffopt_core.mocap.dataset import LICENCES, build_dataset, find_duplicates, list_clips
from diffopt_core.mocap.stats import archive_stats, format_stats


def _build(args: argparse.Namespace) -> int:
    files = list_clips(Path(args.data), args.groups)
    total = len(files) - len(find_duplicates(Path(args.data), files))
    bar = lambda it: tqdm(it, total=total, desc="mocap", unit="clip", file=sys.stderr)  # noqa: E731
    summary = build_dataset(Path(args.data), Path(args.out), groups=tuple(args.groups), fps=args.fps,
                            min_seconds=args.min_seconds, workers=args.workers, progress=bar,
                            proportions=args.proportions)
    for rel, err in summary.broken:
        print(f"broken: {rel}: {err}", file=sys.stderr)
    print(summary.line())
    return 0


def _stats(args: argparse.Namespace) -> int:
    print(format_stats(archive_stats(Path(args.archive))))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("mocap", help="motion-capture data tools")
    sub = parser.add_subparsers(dest="mocap_command", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="retarget every clip to the canonical joints at 20 fps, write one npz")
    b.add_argument("--data", default="../shared/data/mocap", help="mocap root holding bandai/ and cmu/")
    b.add_argument("--out", default="runs/mocap20.npz", help="output npz")
    b.add_argument("--groups", nargs="+", default=["bandai", "cmu"], choices=sorted(LICENCES),
                   help="licence groups to include (cmu alone gives a permissively licensed archive)")
    b.add_argument("--fps", type=float, default=20.0, help="output frame rate")
    b.add_argument("--min-seconds", type=float, default=2.0, help="skip clips shorter than this")
    b.add_argument("--workers", type=int, default=1, choices=(1, 2), help="parallel processes")
    b.add_argument("--proportions", choices=("source", "canonical"), default="source",
                   help="keep each rig's bone lengths, or give every clip the canonical body's (HumanML3D-style)")
    b.set_defaults(func=_build)
    st = sub.add_parser("stats", help="per-skeleton proportions and floor of a built archive (Markdown table)")
    st.add_argument("archive", nargs="?", default="runs/mocap20.npz", help="npz written by `mocap build`")
    st.set_defaults(func=_stats)

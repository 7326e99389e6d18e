"""`diffopt run INPUT --out DIR`: track (for a video), fit and export, the pipeline the service's worker runs.

Shows a progress bar (stage, percent, elapsed time, ETA) and the fit's warnings on stderr, with the keypoint
model's own log noise silenced unless --verbose, and prints the written artifacts to stdout; report.json (when
exported) records the run's whole configuration (`pipeline.RunConfig`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from diffopt_core.body.canonical import BODY_MODEL_NAME
from diffopt_core.jobspec import (DEFAULT_EXPORTS, DEFAULT_FOOT_LOCK, DEFAULT_PRESET, DEFAULT_PRIOR, DEFAULT_RIG,
                                  DEFAULT_THREADS, EXPORTS, FOOT_LOCK_MODES, PRESETS, PRIORS, RIGS, PipelineOptions,
                                  parse_exports)
from diffopt_core.video.cli import add_video_options


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `run` subcommand."""
    r = subparsers.add_parser("run", help="video or bundle -> motion.npz, GLB, BVH, report (track + fit + export)",
                              description="Track (for a video), fit and export: the pipeline the service's worker runs.")
    r.add_argument("input", type=Path, help="a video or a track bundle (.npz)")
    r.add_argument("--out", type=Path, required=True, help="output directory")
    add_video_options(r)
    r.add_argument("--preset", default=DEFAULT_PRESET, choices=PRESETS, help="fit preset")
    r.add_argument("--threads", type=int, default=DEFAULT_THREADS, help="torch threads for the run")
    r.add_argument("--exports", default=None, help=f"comma-separated subset of {','.join(EXPORTS)} (default "
                                                   f"{','.join(DEFAULT_EXPORTS)}; fbx needs blender on PATH)")
    r.add_argument("--foot-lock", default=DEFAULT_FOOT_LOCK, choices=FOOT_LOCK_MODES,
                   help=f"foot contacts from the body odometer in the fit (default {DEFAULT_FOOT_LOCK})")
    r.add_argument("--prior", default=DEFAULT_PRIOR, choices=PRIORS,
                   help=f"motion prior of the fit (default {DEFAULT_PRIOR}, non-commercial data; cmu: permissive; "
                        "diffopt_core/prior/MODEL_CARD.md)")
    r.add_argument("--rig", default=DEFAULT_RIG, choices=RIGS,
                   help=f"skeleton of the GLB, BVH and FBX: bone names, hierarchy, rest pose (default {DEFAULT_RIG}; "
                        "docs/exports.md)")
    r.add_argument("--body", default=BODY_MODEL_NAME, metavar="NAME",
                   help="body model: the shipped one or a name installed by `diffopt body import-smpl`")
    r.set_defaults(func=_run)


def run_options(args: argparse.Namespace) -> PipelineOptions:
    """The job spec of a `diffopt run` command line."""
    return PipelineOptions(preset=args.preset, fps=args.fps, trim_start_s=args.start, trim_end_s=args.end,
                           exports=parse_exports(args.exports), body_model=args.body, foot_lock=args.foot_lock,
                           prior=args.prior, rig=args.rig, height_m=args.height_m)


def _run(args: argparse.Namespace) -> int:
    from diffopt_core.cli import ProgressBar, body_dir_from_env, console  # noqa: PLC0415
    from diffopt_core.pipeline import run_pipeline  # noqa: PLC0415
    from diffopt_core.runtime import set_threads  # noqa: PLC0415

    set_threads(args.threads)
    options = run_options(args)
    with console(args.verbose):
        bar = ProgressBar()

        def warn(report: dict) -> None:
            for w in report.get("warnings", []):
                bar.write(f"warning: {w}")

        try:
            artifacts = run_pipeline(args.input, args.out, options, body_dir=body_dir_from_env(), on_report=warn,
                                     on_progress=lambda p: bar.update(p.stage, p.fraction, p.step, p.total))
        finally:
            bar.close()
    for a in artifacts:
        print(a.path)
    return 0

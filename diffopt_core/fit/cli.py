"""`diffopt fit BUNDLE --out DIR`: run the three-stage fit on a track bundle; writes motion.npz and report.json
(the same report as `diffopt run`: `pipeline.write_report`)."""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import (DEFAULT_PRESET, DEFAULT_PRIOR, DEFAULT_THREADS, FOOT_LOCK_MODES, PRESETS, PRIORS,
                                  PipelineOptions)


def _load_config_file(path: Path) -> dict:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None
    try:
        return tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: not valid {'TOML' if path.suffix == '.toml' else 'JSON'}: {exc}") from None


def config_data(args: argparse.Namespace) -> dict:
    """The fit's settings from the command line: the --config file's, then the flags', with the preset named."""
    data = _load_config_file(args.config) if args.config else {}
    data.setdefault("preset", args.preset)
    if args.iters is not None:
        data["iters"] = dict(zip(("warmup", "guidance", "finetune"), args.iters))
    if args.seed is not None:
        data["seed"] = args.seed
    if args.no_prior:
        data["use_prior"] = False
    if args.foot_lock is not None:
        data["foot_lock"] = args.foot_lock
    return data


def run_fit(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from diffopt_core.body.model import body_for
    from diffopt_core.cli import body_dir_from_env
    from diffopt_core.fit import config_from_dict, fit
    from diffopt_core.io.bundle import load_bundle
    from diffopt_core.io.motion import save_motion
    from diffopt_core.pipeline import RunConfig, subject_summary, write_report
    from diffopt_core.odometer import load_named_odometer
    from diffopt_core.prior import SDSConfig, load_named_prior
    from diffopt_core.runtime import set_threads

    set_threads(args.threads)
    bundle = load_bundle(args.bundle)
    body = body_for(args.body, body_dir_from_env())
    data = config_data(args)
    cfg = config_from_dict(data)
    prior = load_named_prior(args.prior, SDSConfig()) if cfg.use_prior else None
    overrides = {k: v for k, v in data.items() if k not in ("preset", "foot_lock")}
    options = PipelineOptions(preset=data["preset"], body_model=body.name, exports=("npz", "report"),
                              foot_lock=cfg.foot_lock, prior=args.prior, fit_overrides=overrides)
    run = RunConfig(options=options, fit=cfg, sds=None if prior is None else prior.config)
    args.out.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=1000, unit="", bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining}",
               file=sys.stderr, disable=args.quiet)

    def on_progress(p) -> None:
        bar.set_description_str(f"{p.stage:>8} {p.step}/{p.total} loss {p.losses.get('total', 0.0):.4f}")
        bar.n = int(1000 * p.fraction)
        bar.refresh()

    result = fit(bundle, cfg, prior, on_progress=on_progress, body=body, odometer=load_named_odometer(args.prior))
    bar.close()
    save_motion(result.motion, args.out / "motion.npz")
    write_report(args.out, run, result.report, subject=subject_summary(bundle, body))
    r = result.report
    print(f"fitted {r['frames']} frames at {r['fps']:g} fps in {r['seconds_total']:.1f} s; "
          f"prior {'ON (' + str(r['prior']['name']) + ')' if r['prior']['used'] else 'OFF'}; "
          f"body {body.name}; mean reprojection error {r['reprojection_px']:.1f} px")
    for w in r["warnings"]:
        print(f"warning: {w}")
    print(f"wrote {args.out / 'motion.npz'} and {args.out / 'report.json'}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("fit", help="fit a track bundle (three DiffOpt stages)", description=__doc__)
    p.add_argument("bundle", type=Path, help="track bundle .npz (docs/bundle.md)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--config", type=Path, help="JSON or TOML file of FitConfig fields, e.g. {\"preset\": \"fast\"}")
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=PRESETS)
    p.add_argument("--iters", type=int, nargs=3, metavar=("WARMUP", "GUIDANCE", "FINETUNE"))
    p.add_argument("--seed", type=int)
    p.add_argument("--no-prior", action="store_true", help="switch the diffusion prior's SDS term off")
    p.add_argument("--prior", default=DEFAULT_PRIOR, choices=PRIORS,
                   help=f"motion prior (default {DEFAULT_PRIOR}, non-commercial data; cmu: permissive)")
    p.add_argument("--foot-lock", default=None, choices=FOOT_LOCK_MODES,
                   help="foot contacts from the body odometer in stages 2-3 (default auto)")
    p.add_argument("--body", default=None, metavar="NAME|PATH",
                   help="body model: an installed name (`diffopt body list`) or an asset .npz; default the shipped one")
    p.add_argument("--threads", type=int, default=DEFAULT_THREADS, help="torch threads for the fit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_fit)

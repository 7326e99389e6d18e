"""`diffopt bench` (the accuracy benchmark), `diffopt scenario` (measure a preset's generated inputs) and
`diffopt render-bench` (the same clips rendered by Blender and run through the video front-end).

Clips are mocap files (BVH plain or .gz, ASF/AMC). By default `bench` refuses clips the shipped prior was trained
on: it benchmarks only the prior's held-out clips (`--allow-seen-clips` overrides, and says so in the JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from diffopt_core import __version__
from diffopt_core.errors import ConfigError
from diffopt_core.eval.bench import METHODS, PROTOCOLS, BenchConfig, run_benchmark
from diffopt_core.eval.clips import load_mocap_clip, segments
from diffopt_core.eval.inputs import FIGURES, measure_inputs
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import PRESETS, scenario_preset
from diffopt_core.eval.tables import load_result, per_clip_table, summary_table, write_json
from diffopt_core.jobspec import DEFAULT_PRIOR, PRIORS
from diffopt_core.runtime import set_threads


def held_out_names(prior: object | None) -> list[str] | None:
    """The prior's held-out clip names, or None when there is no prior."""
    model = getattr(prior, "model", None)
    return None if model is None else list(getattr(model, "held_out", []))


def prior_groups(prior: object | None) -> list[str] | None:
    """The data groups the prior trained on (the first folder of a clip's name: bandai, cmu), None if unknown."""
    model = getattr(prior, "model", None)
    groups = None if model is None else getattr(model, "meta", {}).get("groups")
    return None if not groups else list(groups)


def check_clips(names: list[str], held: list[str] | None, allow_seen: bool,
                groups: list[str] | None = None) -> list[str]:
    """Warnings for the JSON; raises ConfigError for a clip the prior was trained on unless allowed. A clip is seen
    when it is not held out and, where the prior's `groups` are known, of one of them (a CMU-only prior never saw
    a Bandai clip)."""
    if held is None:
        return ["no trained prior is installed: every clip is unseen, and diffopt runs without the SDS term"]
    held_set = set(held)
    seen = [n for n in names if n not in held_set and (groups is None or n.split("/")[0] in groups)]
    if seen and not allow_seen:
        raise ConfigError(f"{len(seen)} clip(s) are in the prior's training set ({', '.join(seen[:3])}"
                          f"{', ...' if len(seen) > 3 else ''}); benchmark on held-out clips or pass "
                          "--allow-seen-clips")
    return [f"clip seen by the prior in training: {n}" for n in seen]


def machine() -> str:
    """CPU model and count, for the JSON and the docs."""
    model = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} CPU(s)"


def git_commit() -> str | None:
    """The source checkout's commit (with '+dirty' for uncommitted changes), or None outside a git checkout."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "diffopt_core"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def _prior_steps(prior: object | None) -> int | None:
    """Training steps of the prior checkpoint, from its metadata."""
    meta = getattr(getattr(prior, "model", None), "meta", None) or {}
    return meta.get("steps")


def _overrides(text: str) -> dict:
    """--overrides: a JSON object of nested FitConfig options."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"--overrides is not JSON ({e}): {text!r}") from None
    if not isinstance(value, dict):
        raise ConfigError(f"--overrides must be a JSON object of FitConfig options, got {text!r}")
    return value


def _bench(args: argparse.Namespace) -> int:
    from diffopt_core.odometer import load_named_odometer
    from diffopt_core.prior import load_named_prior, load_prior

    set_threads(args.threads)
    cfg = BenchConfig(preset=args.preset, seeds=tuple(args.seeds), protocol=args.protocol,
                      methods=tuple(args.methods), max_frames=args.max_frames, fit_preset=args.fit_preset,
                      iters=tuple(args.iters) if args.iters else None, threads=args.threads,
                      with_vertices=not args.no_vertices, fit_overrides=_overrides(args.overrides))
    cfg.check()
    clips = [load_mocap_clip(p) for p in args.clips]
    prior = load_named_prior(args.prior) if args.prior in PRIORS else load_prior(args.prior)
    odometer = load_named_odometer(args.prior if args.prior in PRIORS else DEFAULT_PRIOR)
    warnings = check_clips([c.name for c in clips], held_out_names(prior), args.allow_seen_clips, prior_groups(prior))
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    t0 = time.perf_counter()
    meta = {"command": "diffopt " + " ".join(sys.argv[1:]), "software_version": __version__,
            "machine": f"{machine()}, {args.threads} torch thread(s)",
            "prior": getattr(prior, "name", None), "prior_steps": _prior_steps(prior), "git_commit": git_commit(),
            "warnings": warnings}

    def save(partial) -> None:
        if args.json:
            write_json(partial, {**meta, "wall_s": time.perf_counter() - t0, "complete": False}, args.json)

    done = None
    if args.resume and args.json and Path(args.json).is_file():
        earlier, earlier_meta = load_result(args.json)
        if earlier.config != cfg:
            raise ConfigError(f"--resume: {args.json} was written by another configuration ({earlier.config}); "
                              "use a new --json path")
        done = earlier.records
        t0 -= float(earlier_meta.get("wall_s", 0.0))
        print(f"resuming: {len(done)} run(s) already in {args.json}", file=sys.stderr)
    result = run_benchmark(clips, cfg, prior, log=lambda s: print(s, file=sys.stderr, flush=True), on_record=save,
                           done=done, odometer=odometer)
    wall = time.perf_counter() - t0
    print(f"\n## {args.protocol}, preset {args.preset}, seeds {' '.join(map(str, args.seeds))}, prior "
          f"{getattr(prior, 'name', None) or 'none'}: MPJPE / G-MPJPE (mm)\n")
    print(per_clip_table(result))
    print("\n## means over clips\n")
    print(summary_table(result))
    print(f"\nwall time {wall:.0f} s", flush=True)
    if args.json:
        write_json(result, {**meta, "wall_s": wall, "complete": True}, args.json)
    return 0


def _scenario(args: argparse.Namespace) -> int:
    cfg = scenario_preset(args.preset)
    rows = []
    for path in args.clips:
        clip = load_mocap_clip(path)
        for seg in segments(clip, cfg.fps, args.protocol, max_frames=args.max_frames):
            for seed in args.seeds:
                m = measure_inputs(make_scenario(seg.clip, cfg, seed, seg.start, seg.length))
                rows.append(m)
                print(f"{clip.name}@{seg.start}+{seg.length} seed={seed}: "
                      + ", ".join(f"{k}={m[k]:.2f}" for k in FIGURES), flush=True)
    mean = {k: float(np.nanmean([r[k] for r in rows])) for k in FIGURES}
    print(f"\nmean over {len(rows)} scenario(s), preset {args.preset}:")
    for k in FIGURES:
        print(f"  {k:26s} {mean[k]:9.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"preset": args.preset, "mean": mean, "runs": rows}, f, indent=1)
    return 0


def _render_bench(args: argparse.Namespace) -> int:
    from diffopt_core.eval import render_bench as RB
    from diffopt_core.eval.render import RenderConfig
    from diffopt_core.fit.config import fit_preset, replace_nested
    from diffopt_core.io.fbx import BLENDER_INSTALL

    if args.table:
        loaded = [RB.load_records(Path(p)) for p in args.table]
        records = RB.merge_records([recs for recs, _ in loaded])
        wall = sum(float(m.get("wall_s") or 0.0) for _, m in loaded)
        print(RB.markdown(records, {"wall_s": wall}))
        if "follow" in {r["preset"] for r in records}:
            print("\nThe follow preset's paths:\n\n" + RB.follow_checks(records))
        if args.compare:
            synthetic = json.loads(Path(args.compare).read_text())
            print("\nSynthetic inputs beside rendered video, MPJPE / G-MPJPE (mm):\n\n"
                  + RB.compare_table(records, synthetic))
        return 0
    if not args.clips:
        print("error: --clips is required (or --table JSON)", file=sys.stderr)
        return 2
    overrides = _overrides(args.overrides)
    replace_nested(fit_preset(args.fit_preset), overrides)  # a bad override fails here, not once per video
    import shutil

    if shutil.which(args.blender) is None:
        print(f"error: the rendered benchmark needs Blender: '{args.blender}' is not on PATH "
              f"({BLENDER_INSTALL})", file=sys.stderr)
        return 2
    from diffopt_core.prior import load_default_prior

    set_threads(args.threads)
    cfg = RB.RenderBenchConfig(presets=tuple(args.presets), seeds=tuple(args.seeds), methods=tuple(args.methods),
                               frames=args.frames, fit_preset=args.fit_preset, with_vertices=args.vertices,
                               fit_overrides=overrides)
    rcfg = RenderConfig(image_size=tuple(args.size))
    clips = [load_mocap_clip(p) for p in args.clips]
    prior = load_default_prior() if any(m not in ("init", "init-body") for m in cfg.methods) else None
    if prior is not None:
        names = [c.name for c in clips]
        for w in check_clips(names, held_out_names(prior), args.allow_seen_clips, prior_groups(prior)):
            print(f"warning: {w}", file=sys.stderr)
    meta = {"command": "diffopt " + " ".join(sys.argv[1:]), "software_version": __version__,
            "machine": f"{machine()}, {args.threads} torch thread(s)", "git_commit": git_commit(),
            "prior": getattr(prior, "name", None)}
    records = RB.run_render_bench(args.clips, cfg, rcfg, Path(args.cache), Path(args.json) if args.json else None,
                                  prior, meta, log=lambda s: print(s, file=sys.stderr, flush=True))
    print(RB.markdown(records, RB.load_records(Path(args.json))[1] if args.json else {}))
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clips", nargs="+", required=True, metavar="PATH", help="mocap files (BVH[.gz], AMC[.gz])")
    p.add_argument("--preset", default="emdb-like", choices=sorted(PRESETS), help="scenario preset")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="scenario seeds")
    p.add_argument("--protocol", default="trimmed", choices=PROTOCOLS)
    p.add_argument("--max-frames", type=int, default=None, help="frame budget per clip")
    p.add_argument("--json", default=None, metavar="PATH", help="write every number to this JSON file")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `bench` and `scenario` to the `diffopt` command line."""
    b = subparsers.add_parser("bench", help="accuracy benchmark on synthetic scenarios from mocap clips",
                              description=__doc__.splitlines()[0])
    _common(b)
    b.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    b.add_argument("--fit-preset", default="default", help="FitConfig preset of the optimising methods")
    b.add_argument("--iters", nargs=3, type=int, metavar=("WARMUP", "GUIDANCE", "FINETUNE"), default=None)
    b.add_argument("--threads", type=int, default=1, help="torch threads (default 1; the machine is shared)")
    b.add_argument("--no-vertices", action="store_true", help="skip MPVPE / G-MPVPE (skinning)")
    b.add_argument("--prior", default=DEFAULT_PRIOR, metavar="NAME|CKPT",
                   help=f"a shipped prior ({', '.join(PRIORS)}; default {DEFAULT_PRIOR}) or a checkpoint file")
    b.add_argument("--allow-seen-clips", action="store_true", help="allow clips the prior was trained on")
    b.add_argument("--overrides", default="{}", metavar="JSON",
                   help="nested FitConfig overrides for every optimising method (a fit variant), e.g. "
                        '\'{"weights": {"camera_reg": 10}}\'')
    b.add_argument("--resume", action="store_true",
                   help="keep the finished runs of an interrupted run in --json and run only the rest")
    b.set_defaults(func=_bench)
    s = subparsers.add_parser("scenario", help="measure the inputs a scenario preset generates")
    _common(s)
    s.set_defaults(func=_scenario)
    from diffopt_core.eval.render import CAMERA_PRESETS  # noqa: PLC0415  (numpy/scipy only)

    r = subparsers.add_parser("render-bench", help="render held-out mocap in Blender and benchmark the video "
                                                   "front-end + fit on it", description=__doc__.splitlines()[0])
    r.add_argument("--clips", nargs="+", default=None, metavar="PATH", help="mocap files (BVH[.gz], AMC[.gz])")
    r.add_argument("--presets", nargs="+", default=["static", "follow", "pan"], choices=list(CAMERA_PRESETS))
    r.add_argument("--seeds", nargs="+", type=int, default=[0])
    r.add_argument("--methods", nargs="+", default=["init", "init-body", "diffopt", "no-mdm"],
                   choices=list(METHODS))
    r.add_argument("--frames", type=int, default=60, help="frames per clip (its most dynamic window)")
    r.add_argument("--size", nargs=2, type=int, default=[640, 360], metavar=("W", "H"))
    r.add_argument("--fit-preset", default="fast")
    r.add_argument("--overrides", default="{}", metavar="JSON",
                   help='nested FitConfig overrides for every method, e.g. \'{"camera_reg": 10}\' (a fit variant)')
    r.add_argument("--threads", type=int, default=1)
    r.add_argument("--vertices", action="store_true", help="also MPVPE / G-MPVPE")
    r.add_argument("--cache", default="runs/render_bench", help="render cache folder (per clip, preset, seed)")
    r.add_argument("--json", default=None, metavar="PATH", help="results; finished runs in it are skipped")
    r.add_argument("--table", nargs="+", default=None, metavar="JSON",
                   help="print the Markdown tables of results files (merged; wall time summed)")
    r.add_argument("--compare", default=None, metavar="BENCH_JSON",
                   help="with --table: a `diffopt bench` JSON of the same segments, shown beside the rendered one")
    r.add_argument("--blender", default="blender", help="Blender executable")
    r.add_argument("--allow-seen-clips", action="store_true")
    r.set_defaults(func=_render_bench)

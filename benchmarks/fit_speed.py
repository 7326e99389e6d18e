"""Fit time and peak memory against sequence length, on 2 threads.

    python benchmarks/fit_speed.py [--frames 100 300 1000 3000] [--preset default] [--write-docs]

Each length runs in a fresh process (peak RSS = ru_maxrss of that process). The bundle is the emdb-like scenario of
CMU 02_01 (a walk), repeated end to end up to T frames: the content only matters for accuracy, not for cost.
The prior is on when a checkpoint is shipped. With --write-docs the table replaces the "Fit speed" section of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLIP = ROOT.parent / "shared" / "data" / "mocap" / "cmu" / "asfamc" / "02" / "02_01.amc.gz"


def bundle_of_length(T: int):
    import numpy as np

    from diffopt_core.eval.clips import load_mocap_clip
    from diffopt_core.eval.scenario import make_scenario
    from diffopt_core.eval.scenario_config import scenario_preset
    from diffopt_core.io.bundle import validate_bundle_arrays

    sc = make_scenario(load_mocap_clip(CLIP), scenario_preset("emdb-like"), seed=0)
    arrays = sc.bundle.to_arrays()
    n = sc.bundle.num_frames
    reps = -(-T // n)
    for k in ("keypoints", "init_local_rotmats", "cam_R", "cam_t", "cam_intrinsics"):
        arrays[k] = np.concatenate([arrays[k]] * reps)[:T]
    return validate_bundle_arrays(arrays)


def child(T: int, preset: str) -> None:
    import torch

    from diffopt_core.fit import fit, fit_preset
    from diffopt_core.prior import load_default_prior
    from diffopt_core.runtime import set_threads

    set_threads(2)
    bundle = bundle_of_length(T)
    prior = load_default_prior()
    t0 = time.perf_counter()
    result = fit(bundle, fit_preset(preset), prior)
    seconds = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    stages = {s["stage"]: s["seconds"] for s in result.report["stages"]}
    print(json.dumps({"frames": T, "seconds": seconds, "peak_mb": peak_mb, "stages": stages,
                      "prior": result.report["prior"]["used"], "torch": torch.__version__}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 300, 1000, 3000])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--write-docs", action="store_true")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.preset)
        return
    rows = []
    for T in args.frames:
        out = subprocess.run([sys.executable, __file__, "--child", str(T), "--preset", args.preset],
                             capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(f"T={T:5d}  {r['seconds']:8.1f} s  {1000 * r['seconds'] / T:6.1f} ms/frame  peak {r['peak_mb']:7.0f} MB  "
              f"stages {r['stages']}  prior {'on' if r['prior'] else 'off'}", flush=True)
    if args.write_docs:
        write_docs(rows, args)


def write_docs(rows: list[dict], args) -> None:
    cpu = platform.processor() or platform.machine()
    lines = ["## Fit speed", "",
             f"Command: `python benchmarks/fit_speed.py --frames {' '.join(map(str, args.frames))} --preset {args.preset} "
             f"--write-docs` (2 torch threads, {cpu}, prior {'on' if rows[0]['prior'] else 'off'}).", "",
             "| frames | fit time (s) | ms per frame | peak RSS (MB) | warm-up / guidance / fine-tune (s) |",
             "|---:|---:|---:|---:|---|"]
    for r in rows:
        st = r["stages"]
        lines.append(f"| {r['frames']} | {r['seconds']:.1f} | {1000 * r['seconds'] / r['frames']:.1f} | "
                     f"{r['peak_mb']:.0f} | {st.get('warmup', 0):.1f} / {st.get('guidance', 0):.1f} / "
                     f"{st.get('finetune', 0):.1f} |")
    section = "\n".join(lines) + "\n"
    doc = ROOT / "docs" / "benchmarks.md"
    text = doc.read_text() if doc.exists() else "# Benchmarks\n\n"
    if "## Fit speed" in text:
        text = re.sub(r"## Fit speed\n.*?(?=\n## |\Z)", section, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + section
    doc.write_text(text)


if __name__ == "__main__":
    main()

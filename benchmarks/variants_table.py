"""Tabulate `trajectory_variants.py --json` files together, each variant paired against a reference.

    python benchmarks/variants_table.py benchmarks/results/trajectory_guidance_anchor_*.json --reference fit
    python benchmarks/variants_table.py benchmarks/results/trajectory_guidance_anchor_1.json \
        benchmarks/results/trajectory_prior_foot_*.json --by-prior     # the same variants under other priors

Rows are matched by (clip, seed); a variant present in several files takes its first file's rows. Prints the
means of `trajectory_variants.METRICS`, the median path ratio, and, against the reference, the paired mean change
of G-MPJPE with how many scenarios got better and worse.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from trajectory_variants import METRICS


def load_rows(paths: list[Path], by_prior: bool = False) -> dict[str, dict[tuple[str, int], dict]]:
    """variant -> (clip, seed) -> row, the first file that has a variant winning. With `by_prior`, a variant run
    with `--prior FILE` is named "variant @ FILE", so the same variant under different priors stays apart."""
    out: dict[str, dict[tuple[str, int], dict]] = {}
    for path in paths:
        found: dict[str, dict[tuple[str, int], dict]] = {}
        data = json.loads(path.read_text())
        prior = data.get("args", {}).get("prior")
        for row in data["rows"]:
            name = f"{row['variant']} @ {prior}" if by_prior and prior else row["variant"]
            found.setdefault(name, {})[(row["clip"], row["seed"])] = row
        for variant, rows in found.items():
            out.setdefault(variant, rows)
    return out


def table(rows: dict[str, dict[tuple[str, int], dict]], reference: str) -> str:
    ref = rows.get(reference, {})
    lines = ["| variant | n | " + " | ".join(k for _, k in METRICS)
             + f" | path / truth (median) | G-MPJPE vs {reference} (better / worse) |",
             "|---|---:|" + "---:|" * (len(METRICS) + 2)]
    for variant, sel in rows.items():
        vals = list(sel.values())
        paired = [k for k in sel if k in ref]
        diff = np.array([sel[k]["g_mpjpe"] - ref[k]["g_mpjpe"] for k in paired])
        vs = "" if variant == reference or not paired else \
            f"{diff.mean():+.1f} ({int((diff < 0).sum())} / {int((diff > 0).sum())})"
        lines.append(f"| {variant} | {len(vals)} | " + " | ".join(f"{np.nanmean([r[k] for r in vals]):.1f}"
                                                            for _, k in METRICS)
                     + f" | {np.median([r['path_ratio'] for r in vals]):.2f} | {vs} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--reference", default="fit")
    ap.add_argument("--by-prior", action="store_true",
                    help="keep a variant run with another prior (`--prior`) apart, named 'variant @ FILE'")
    args = ap.parse_args()
    print(table(load_rows(args.files, args.by_prior), args.reference))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

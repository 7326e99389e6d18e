"""Render the JSON of `diffopt prior eval --out FILE` as the model card's markdown tables.

Run: python benchmarks/prior_eval_tables.py runs/prior/eval.json
"""

from __future__ import annotations

import json
import sys


def main(path: str) -> None:
    r = json.load(open(path))
    print(f"Command: `{r['command']}` ({r['held_out_clips']} held-out clips, {r['wall_s']} s)\n")
    if "val" in r:
        v = r["val"]
        ts = list(v["trained"])
        print("| t | " + " | ".join(ts) + " |\n|---|" + "---|" * len(ts))
        for k in ("trained", "untrained", "trained_foot_step"):
            if k in v:  # older files lack the foot-step row
                print(f"| {k} | " + " | ".join(f"{v[k][t]:.3f}" for t in ts) + " |")
        print()
    if "samples" in r:
        s = r["samples"]
        keys = ("foot_skate_speed_m_s", "foot_skate_ratio", "moving_share", "foot_skate_ratio_moving",
                "pelvis_speed_m_s", "bone_length_cv", "joint_speed_p50_m_s", "joint_speed_p90_m_s",
                "joint_speed_p99_m_s", "root_height_m")
        keys = tuple(k for k in keys if all(k in row for row in s.values()))  # older files lack the newer columns
        print("| set | n | " + " | ".join(keys) + " |\n|---|---|" + "---|" * len(keys))
        for name, row in s.items():
            print(f"| {name} | {row['n']} | " + " | ".join(f"{row[k]:.3f}" for k in keys) + " |")
        print()
    if "regulariser" in r:
        g = r["regulariser"]
        print(f"Corruption {g['corruption']}; optimisation {g['regularise']}; SDS {g['sds']}\n")
        print("| motion | MPJPE mm | pelvis-relative MPJPE mm | accel error mm/frame^2 |\n|---|---|---|---|")
        one, multi = g["one_step"], g["multi_step"]
        rows = (("corrupted input", one, "corrupted"), ("SDS, 1-step x0", one, "sds"),
                (f"SDS, {g['multi_steps']}-step DDIM x0", multi, "sds"), ("Gaussian smoothing, sigma 2 frames", one,
                                                                            "smooth"))
        for label, src, tag in rows:
            print(f"| {label} | {src[tag + '_mpjpe_mm']:.1f} | {src[tag + '_rel_mpjpe_mm']:.1f} | "
                  f"{src[tag + '_accel_mm']:.1f} |")


if __name__ == "__main__":
    main(sys.argv[1])

"""What the video front-end gets wrong on the rendered benchmark's videos (the cache of `diffopt render-bench`).

    python benchmarks/render_frontend.py [--cache runs/render_bench]

Per cached (clip, preset, seed) with a tracked bundle: frames with a person, the hip midpoint against the true
pelvis projected (px), the start's pelvis depth / true depth, the camera-frame root orientation error (median
and first frame, degrees) and the front-end camera's errors (`render_bench.camera_errors`). Needs no Blender.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from diffopt_core.eval.render import load_truth
from diffopt_core.eval.render_bench import (camera_errors, detection_share, front_end_errors,
                                            pelvis_track_error_px)
from diffopt_core.io.bundle import load_bundle


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path("runs/render_bench"))
    args = ap.parse_args()
    print("| video | detected % | hip px | depth ratio | root ° (median) | root ° (frame 0) | cam rot ° | cam scale |")
    print("|---|---|---|---|---|---|---|---|")
    for folder in sorted(p for p in args.cache.iterdir() if (p / "bundle.npz").is_file()):
        truth, camera = load_truth(folder / "truth.npz")
        bundle = load_bundle(folder / "bundle.npz")
        fe = front_end_errors(bundle, truth.joints_world, truth.global_rotmats, camera)
        cam = camera_errors(bundle.cam_R, bundle.cam_t, camera)
        name = folder.name.rsplit("_", 1)[0].replace("dataset-2_", "").replace("dataset-1_", "")
        print(f"| {name} | {100 * detection_share(bundle):.0f} | "
              f"{pelvis_track_error_px(bundle, truth.joints_world, camera):.1f} | {fe['depth_ratio']:.2f} | "
              f"{fe['root_deg']:.1f} | {fe['root0_deg']:.1f} | {cam['rot_deg']:.2f} | {cam['scale']:.2f} |")


if __name__ == "__main__":
    main()

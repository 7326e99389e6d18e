"""What the video front-end gets wrong on the rendered benchmark's videos (the cache of `diffopt render-bench`).

    python benchmarks/render_frontend.py [--cache runs/render_bench]

Per cached (clip, preset, seed) with a tracked bundle: frames with a person, the hip midpoint against the true
pelvis projected (px), the start's pelvis depth / true depth, the camera-frame root orientation error (median
and first frame, degrees), the median distance of MediaPipe's COCO-17 points (confidence >= 0.3) from the true
body's own COCO-17 points projected (what the synthetic bench's keypoints are, before noise), the share of that
error that is a per-clip bias (median over joints of |mean offset| / median |offset|: 1 = a constant offset per
joint, near 0 = zero-mean noise as the synthetic bench draws it), and the front-end
camera's errors (`render_bench.camera_errors`). Needs no Blender.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from diffopt_core.eval.render import load_truth
from diffopt_core.eval.render_bench import (camera_errors, detection_share, front_end_errors,
                                            pelvis_track_error_px)
from diffopt_core.body.model import load_body
from diffopt_core.eval.ground_truth import GroundTruth
from diffopt_core.eval.scenario import TrueCamera, true_coco_points
from diffopt_core.geometry.arrays import project_points
from diffopt_core.io.bundle import TrackBundle, load_bundle


def cached_folders(cache: Path) -> list[Path]:
    """The folders of a render-bench cache with a tracked bundle, sorted."""
    return sorted(p for p in cache.iterdir() if (p / "bundle.npz").is_file())


def cached_video(folder: Path) -> tuple[str, GroundTruth, TrueCamera, TrackBundle]:
    """(short name, GroundTruth, TrueCamera, TrackBundle) of one cached folder."""
    truth, camera = load_truth(folder / "truth.npz")
    name = folder.name.rsplit("_", 1)[0].replace("dataset-2_", "").replace("dataset-1_", "")
    return name, truth, camera, load_bundle(folder / "bundle.npz")


def cached_videos(cache: Path) -> Iterator[tuple[str, GroundTruth, TrueCamera, TrackBundle]]:
    """`cached_video` per folder of a render-bench cache with a tracked bundle."""
    for folder in cached_folders(cache):
        yield cached_video(folder)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path("runs/render_bench"))
    args = ap.parse_args()
    body = load_body()
    print("| video | detected % | hip px | keypoints px | keypoint bias share | depth ratio | root ° (median) "
          "| root ° (frame 0) | cam rot ° | cam scale |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, truth, camera, bundle in cached_videos(args.cache):
        fe = front_end_errors(bundle, truth.joints_world, truth.global_rotmats, camera)
        cam = camera_errors(bundle.cam_R, bundle.cam_t, camera)
        uv, _ = project_points(true_coco_points(truth, body), camera.R, camera.t, camera.intrinsics)
        ok = bundle.keypoints[..., 2] >= 0.3
        d = bundle.keypoints[..., :2] - uv
        kp = float(np.median(np.linalg.norm(d, axis=-1)[ok]))
        bias = float(np.median([np.linalg.norm(d[ok[:, j], j].mean(0)) / np.median(np.linalg.norm(d[ok[:, j], j], axis=-1))
                                for j in range(d.shape[1]) if ok[:, j].sum() > 1]))
        print(f"| {name} | {100 * detection_share(bundle):.0f} | "
              f"{pelvis_track_error_px(bundle, truth.joints_world, camera):.1f} | {kp:.1f} | {bias:.2f} | "
              f"{fe['depth_ratio']:.2f} | "
              f"{fe['root_deg']:.1f} | {fe['root0_deg']:.1f} | {cam['rot_deg']:.2f} | {cam['scale']:.2f} |")


if __name__ == "__main__":
    main()

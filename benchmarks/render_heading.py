"""Why the heading correction failed on pixels: the body odometer's direction of travel on the rendered videos.

    python benchmarks/render_heading.py [--cache runs/render_bench_100]

Per cached (clip, preset, seed) of `diffopt render-bench` whose camera moves: the mean direction of travel that
the odometer reads in the body's heading frame (degrees, + towards the body's left), once on the front-end's
poses (`FitStart.velocity_heading`, what the start uses) and once on the true joints of the same frames; the
heading correction the start would apply with it switched on (`path.heading_from_travel`); and the true and the
recovered (no correction) direction of travel relative to the first frame's heading, which is what the glamr
protocol aligns. Needs no Blender.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from diffopt_core.body.model import load_body
from diffopt_core.eval.alignment import heading_from_rotmats
from diffopt_core.fit import fit_preset, initial_motion
from diffopt_core.fit.body_path import BodyPathConfig
from diffopt_core.fit.start import prepare_start
from diffopt_core.odometer import load_default_odometer
from render_frontend import cached_videos


def travel_angle_deg(v: np.ndarray) -> float:
    """Direction of the mean (T, 2) heading-frame velocity (x, z), degrees from +Z towards +X."""
    return float(np.degrees(np.arctan2(v[:, 0].mean(), v[:, 1].mean())))


def travel_from_first_heading_deg(joints: np.ndarray, root_R: np.ndarray) -> float:
    """The pelvis's net direction of travel relative to the first frame's heading, degrees."""
    d = joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]
    return float(np.degrees(np.angle(np.exp(1j * (np.arctan2(d[0], d[1]) - heading_from_rotmats(root_R)[0])))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path("runs/render_bench_100"))
    args = ap.parse_args()
    body, odometer = load_body(), load_default_odometer()
    print("| video | odometer travel °, front-end poses | on the true joints | correction ° (if on) "
          "| true travel from first heading ° | recovered, no correction ° |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, truth, _, bundle in cached_videos(args.cache):
        if bundle.cam_static:
            continue
        on = prepare_start(bundle, body, odometer, BodyPathConfig(heading_from_travel=True))
        joints = truth.joints_world
        clean = odometer.predict(torch.as_tensor(joints - joints[:, :1], dtype=torch.float32), bundle.fps)
        motion = initial_motion(bundle, fit_preset("default"), body, odometer=odometer)
        print(f"| {name} | {travel_angle_deg(on.velocity_heading.numpy()):.1f} | "
              f"{travel_angle_deg(clean.velocity_heading.double().numpy()):.1f} | {on.heading_correction_deg:.1f} | "
              f"{travel_from_first_heading_deg(joints, truth.local_rotmats[:, 0]):.1f} | "
              f"{travel_from_first_heading_deg(motion.joints_world, motion.local_rotmats[:, 0]):.1f} |")


if __name__ == "__main__":
    main()

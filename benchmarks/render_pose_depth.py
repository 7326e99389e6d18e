"""Is MediaPipe's depth flattened or only noisy, and how far is the front-end's yaw about the viewing ray off?

    python benchmarks/render_pose_depth.py [--cache runs/render_bench_100] [--preset follow]

Per cached video of `diffopt render-bench` (run it first; the videos are tracked again here, for MediaPipe's world
landmarks, which the bundle does not keep): over the eight limb segments (upper and lower arms and legs), the
MediaPipe landmark offset against the true joints' offset in the true camera's frame:
  depth spread     standard deviation of MediaPipe's depth offsets / the truth's (flattening would make it small)
  depth corr       correlation of the two depth offsets
  true-on-mp slope least-squares slope of the true depth offset on MediaPipe's (the stretch that best predicts
                   the truth: about 1 means noise, not flattening)
  length ratio     mean MediaPipe segment length / the true one
and the bundle's root orientation against the truth as a yaw about the viewing ray (forward axis projected on
the camera's x-z plane, relative to the ray to the pelvis): mean and standard deviation of the error, degrees.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from render_frontend import cached_folders, cached_video

from diffopt_core.body.canonical import JOINT_INDEX
from diffopt_core.video.keypoints import MP_INDEX
from diffopt_core.video.track import track_config, track_video_detailed

LIMBS = (("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_hip", "right_knee"),
         ("right_knee", "right_ankle"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"))


def wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def yaw_about_ray_deg(R_cam_from_pelvis: np.ndarray, pelvis_cam: np.ndarray) -> np.ndarray:
    """(T,) the body's forward (+Z) axis about the camera's vertical, relative to the ray to the pelvis."""
    f = R_cam_from_pelvis[:, :, 2]
    return wrap_deg(np.degrees(np.arctan2(f[:, 0], f[:, 2]) - np.arctan2(pelvis_cam[:, 0], pelvis_cam[:, 2])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path("runs/render_bench_100"))
    ap.add_argument("--preset", default="follow")
    args = ap.parse_args()
    print("| video | depth spread | depth corr | true-on-mp slope | length ratio | yaw error mean ° | yaw error sd ° |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for folder in cached_folders(args.cache):
        if f"_{args.preset}_" not in folder.name:
            continue
        name, truth, camera, bundle = cached_video(folder)
        world = track_video_detailed(folder / "video.mp4", track_config()).landmarks.world
        joints_cam = np.einsum("tij,tnj->tni", camera.R, truth.joints_world) + camera.t[:, None]
        mp = np.concatenate([world[:, MP_INDEX[a]] - world[:, MP_INDEX[b]] for a, b in LIMBS])
        tr = np.concatenate([joints_cam[:, JOINT_INDEX[a]] - joints_cam[:, JOINT_INDEX[b]] for a, b in LIMBS])
        ok = np.isfinite(mp).all(1)
        mp, tr = mp[ok], tr[ok]
        corr = float(np.corrcoef(mp[:, 2], tr[:, 2])[0, 1])
        slope = float((mp[:, 2] * tr[:, 2]).sum() / (mp[:, 2] ** 2).sum())
        R_true = np.einsum("tij,tjk->tik", camera.R, truth.global_rotmats[:, 0])
        err = wrap_deg(yaw_about_ray_deg(bundle.init_local_rotmats[:, 0], joints_cam[:, 0])
                       - yaw_about_ray_deg(R_true, joints_cam[:, 0]))
        print(f"| {name} | {mp[:, 2].std() / tr[:, 2].std():.2f} | {corr:.2f} | {slope:.2f} | "
              f"{np.linalg.norm(mp, axis=1).mean() / np.linalg.norm(tr, axis=1).mean():.2f} | {err.mean():.1f} | "
              f"{err.std():.1f} |")


if __name__ == "__main__":
    main()

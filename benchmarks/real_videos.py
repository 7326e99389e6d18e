"""Physics of the recovered motion on the shared real videos (no ground truth): path, camera, feet, reprojection.

    python benchmarks/real_videos.py --preset default --label main        # fits every video, writes the table
    python benchmarks/real_videos.py --table benchmarks/results/real_videos_main.json
    python benchmarks/real_videos.py --mocap-reference CLIP [CLIP ...]   # the foot columns on real mocap

Each video is tracked once into runs/videos/<name>/bundle.npz (reused when present), then fitted; results are
written after every video, so an interrupted run continues. Per video:
  net_m, path_m, net_speed_ms, mean_speed_ms   pelvis net horizontal displacement, horizontal path length (after a
                                              0.1 s smoothing, so per-frame jitter does not count as walking), and
                                              both divided by the duration
  camera_path_m                               length of the camera-centre path
  near_floor_share                            frames with some foot point within 5 cm of its planted height
  skate_ms                                    mean planar speed of foot points near the floor on two consecutive frames
  ankle_low_m                                 lowest ankle height minus the rest ankle height
  reprojection_px                             mean 2D error of the fit against the detections
  cadence_steps_s, step_m                     steps per second from the 2D ankles alone (`cadence_steps_s`), and
                                              net_speed_ms / cadence: metres per step
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d, uniform_filter1d

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from diffopt_core.body.canonical import FOOT_JOINTS, JOINT_INDEX  # noqa: E402
from diffopt_core.io.motion import MotionData  # noqa: E402

VIDEOS = ROOT.parent / "shared" / "data" / "videos"
NEAR_FLOOR_M = 0.05


def physics(m: MotionData) -> dict[str, float]:
    """The module docstring's numbers for one motion (floor at y = 0, as motion.npz has it)."""
    T, fps = len(m.joints_world), float(m.fps)
    duration = max(T - 1, 1) / fps
    pelvis = gaussian_filter1d(m.joints_world[:, 0, [0, 2]], 0.1 * fps, axis=0, mode="nearest")
    path = float(np.linalg.norm(np.diff(pelvis, axis=0), axis=1).sum())
    net = float(np.linalg.norm(pelvis[-1] - pelvis[0]))
    centres = -np.einsum("tba,tb->ta", m.cam_R, m.cam_t)
    return {
        "frames": T, "seconds": round(duration, 2), "net_m": net, "path_m": path, "net_speed_ms": net / duration,
        "mean_speed_ms": path / duration,
        "camera_path_m": float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum()),
        **foot_physics(m.joints_world, m.rest_joints, fps),
    }


def foot_physics(joints: np.ndarray, rest_joints: np.ndarray, fps: float) -> dict[str, float]:
    """near_floor_share, skate_ms and ankle_low_m of (T, 22, 3) joints (floor at y = 0)."""
    feet = joints[:, list(FOOT_JOINTS)]
    height = feet[..., 1] - rest_joints[list(FOOT_JOINTS), 1]
    near = height < NEAR_FLOOR_M
    both = near[1:] & near[:-1]
    step = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
    ankles = [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]
    return {"near_floor_share": float(near.any(1).mean()),
            "skate_ms": float(step[both].mean()) if both.any() else float("nan"),
            "ankle_low_m": float((joints[:, ankles, 1] - rest_joints[ankles, 1]).min())}


def mocap_reference(paths: list[Path], fps: float = 30.0) -> str:
    """The foot columns on real motion: each clip's ground truth as the benchmark builds it (the canonical body,
    floor at y = 0), whole clip at `fps`. What a perfect recovery of that motion would score."""
    from diffopt_core.eval.clips import load_mocap_clip
    from diffopt_core.eval.ground_truth import build_ground_truth

    lines = ["| clip | frames | mean pelvis speed m/s | near_floor_share | skate_ms | ankle_low_m |",
             "|---|---:|---:|---:|---:|---:|"]
    rows = []
    for path in paths:
        gt = build_ground_truth(load_mocap_clip(path), fps)
        row = foot_physics(gt.joints_world, gt.rest_joints, fps)
        speed = float(np.linalg.norm(np.diff(gt.joints_world[:, 0, [0, 2]], axis=0), axis=1).mean() * fps)
        rows.append((speed, row))
        lines.append(f"| {path.name} | {gt.num_frames} | {speed:.2f} | {row['near_floor_share']:.2f} | "
                     f"{row['skate_ms']:.2f} | {row['ankle_low_m']:.3f} |")
    mean = {k: np.mean([r[k] for _, r in rows]) for k in ("near_floor_share", "skate_ms", "ankle_low_m")}
    lines.append(f"| mean of {len(rows)} | | {np.mean([s for s, _ in rows]):.2f} | {mean['near_floor_share']:.2f} | "
                 f"{mean['skate_ms']:.2f} | {mean['ankle_low_m']:.3f} |")
    return "\n".join(lines)


def cadence_steps_s(keypoints: np.ndarray, fps: float) -> float:
    """Steps per second from the 2D detections alone: the stride frequency is the dominant one (0.25-2 Hz) of the
    two ankles' image offset (x and y, less its 2.5 s running mean), two steps per stride. A check on the recovered
    pace that uses neither the fit nor the camera: speed / cadence is the step length (about 0.5-0.8 m at a walk,
    1-2 m running), and a cadence far below a person's (1.6-2 steps/s walking, 2.5-3 running) means slow motion."""
    left, right = keypoints[:, 15], keypoints[:, 16]  # COCO ankles
    seen = (left[:, 2] > 0) & (right[:, 2] > 0)
    if seen.sum() < 2 * fps:
        return float("nan")
    n = 8 * len(seen)  # zero-padded: a finer frequency grid
    power = np.zeros(n // 2 + 1)
    for axis in (0, 1):
        d = np.interp(np.arange(len(seen)), np.flatnonzero(seen), left[seen, axis] - right[seen, axis])
        d = (d - uniform_filter1d(d, max(1, int(2.5 * fps)), mode="nearest")) * np.hanning(len(d))
        power += np.abs(np.fft.rfft(d, n)) ** 2
    freq = np.fft.rfftfreq(n, 1.0 / fps)
    band = (freq >= 0.25) & (freq <= 2.0)
    return float(2.0 * freq[band][power[band].argmax()])


def _bundle(video: Path) -> Path:
    out = ROOT / "runs" / "videos" / video.stem / "bundle.npz"
    if not out.is_file():
        from diffopt_core.video.track import track_video

        from diffopt_core.io.bundle import save_bundle

        out.parent.mkdir(parents=True, exist_ok=True)
        save_bundle(track_video(video), out)
    return out


def run(preset: str, label: str, overrides: dict, videos: list[Path]) -> Path:
    from diffopt_core.fit import fit, fit_preset
    from diffopt_core.io.bundle import load_bundle
    from diffopt_core.prior import load_default_prior

    dest = ROOT / "benchmarks" / "results" / f"real_videos_{label}.json"
    doc = json.loads(dest.read_text()) if dest.is_file() else {"preset": preset, "overrides": overrides, "videos": {}}
    prior = load_default_prior()
    for video in videos:
        if video.stem in doc["videos"]:
            continue
        bundle = load_bundle(_bundle(video))
        t0 = time.perf_counter()
        result = fit(bundle, fit_preset(preset, **overrides), prior)
        row = physics(result.motion)
        row.update(reprojection_px=result.report["reprojection_px"], fit_s=round(time.perf_counter() - t0, 1),
                   cadence_steps_s=cadence_steps_s(bundle.keypoints, bundle.fps),
                   warnings=result.report["warnings"], start=result.report.get("start"))
        doc["videos"][video.stem] = row
        dest.write_text(json.dumps(doc, indent=1))
        print(f"{video.stem}: net {row['net_m']:.2f} m, {row['net_speed_ms']:.2f} m/s, camera {row['camera_path_m']:.2f}"
              f" m, near floor {row['near_floor_share']:.2f}, skate {row['skate_ms']:.2f} m/s, "
              f"reproj {row['reprojection_px']:.1f} px", flush=True)
    return dest


def table(path: Path) -> str:
    doc = json.loads(path.read_text())
    cols = ("net_m", "path_m", "net_speed_ms", "mean_speed_ms", "camera_path_m", "near_floor_share", "skate_ms",
            "ankle_low_m", "reprojection_px", "cadence_steps_s", "step_m")
    lines = ["| video | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for name, row in sorted(doc["videos"].items()):
        if "cadence_steps_s" in row:  # metres per step at the recovered net speed
            row = {**row, "step_m": row["net_speed_ms"] / row["cadence_steps_s"]}
        lines.append(f"| {name} | " + " | ".join(f"{row[c]:.2f}" if c in row else "" for c in cols) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--label", default="main", help="results go to benchmarks/results/real_videos_<label>.json")
    ap.add_argument("--overrides", default="{}", help="JSON FitConfig overrides")
    ap.add_argument("--videos", nargs="*", default=None, help="names (stems) to run; default all")
    ap.add_argument("--table", type=Path, default=None, help="print the Markdown table of a results file")
    ap.add_argument("--fill-cadence", type=Path, default=None,
                    help="add cadence_steps_s to a results file from the cached bundles (runs/videos/*/bundle.npz)")
    ap.add_argument("--mocap-reference", type=Path, nargs="+", default=None, metavar="CLIP",
                    help="print the foot columns of these mocap clips' ground truth instead (no video, no fit)")
    args = ap.parse_args()
    if args.mocap_reference:
        print(mocap_reference(args.mocap_reference))
        return 0
    if args.fill_cadence:
        from diffopt_core.io.bundle import load_bundle

        doc = json.loads(args.fill_cadence.read_text())
        for name, row in doc["videos"].items():
            b = load_bundle(ROOT / "runs" / "videos" / name / "bundle.npz")
            row["cadence_steps_s"] = cadence_steps_s(b.keypoints, b.fps)
        args.fill_cadence.write_text(json.dumps(doc, indent=1))
        args.table = args.fill_cadence
    if args.table:
        print(table(args.table))
        return 0
    videos = sorted(p for p in VIDEOS.iterdir() if p.suffix in (".mp4", ".avi"))
    if args.videos:
        videos = [v for v in videos if v.stem in args.videos]
    print(table(run(args.preset, args.label, json.loads(args.overrides), videos)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The subject-shape estimate (`diffopt_core.video.subject`) against the zero shape every run used before.

(a) Synthetic, the benchmark's held-out clips (`accuracy_clips.TRIMMED_CLIPS`, each clip's trimmed segment at
30 fps): the ground-truth body (`eval.ground_truth`: shape fitted to the mocap's bone lengths) is posed by the
clip, its joints are corrupted like a 3D landmark regressor's (`eval.corruption.corrupt_landmarks`: per-clip scale
pulled towards a typical height, per-joint bias, slow and white noise, gross outliers, occlusions with low
visibility), and the shape is estimated from them exactly as the front-end does (visibility >= 0.7, per-bone
median, robust prior-regularised fit). Error: mean over the 21 canonical bones of |rest length(estimate) - rest
length(truth)|, millimetres, mean over the seeds; the zero shape is the mean body. Rows: the estimate given the
true height (`--height-m`), with the landmarks' metres (the default) and at a typical height (1.70 m).

(b) Real videos (`../shared/data/videos`, no ground truth): MediaPipe landmarks of the first `--seconds` of each
clip (cached under `--cache`), the estimate from all frames and from each half; stability is the mean per-bone
length difference between the halves' bodies and their height difference.

(c) Downstream, `--fits`: the first `--fit-seconds` of a few videos tracked once (bundle cached under `--cache`),
then fitted twice with the `fast` preset, with the estimated `body_shape` and without it (the zero shape, as
before): the fit's mean reprojection error and the physics of `real_videos.py`.

    python benchmarks/shape_estimate.py --seeds 0 1 2 [--videos [NAME ...]] [--fits NAME ...] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from accuracy_clips import TRIMMED_CLIPS, mocap_root  # noqa: E402
from scale_init import VALIDATION_CLIPS  # noqa: E402

from diffopt_core.body.model import load_body  # noqa: E402
from diffopt_core.body.shape_fit import SKELETON_BONES, rest_bone_lengths  # noqa: E402
from diffopt_core.eval.clips import load_mocap_clip, segments  # noqa: E402
from diffopt_core.eval.corruption import corrupt_landmarks  # noqa: E402
from diffopt_core.eval.ground_truth import build_ground_truth  # noqa: E402
from diffopt_core.eval.scenario import stream  # noqa: E402
from diffopt_core.eval.scenario_config import LandmarkNoiseConfig  # noqa: E402
from diffopt_core.video.subject import SubjectConfig, fit_subject, joint_bone_lengths, robust_lengths  # noqa: E402

FPS = 30.0
MODES = (("stated height", "metric", True), ("landmark metres", "metric", False),
         ("typical height", "proportions", False))
"""Row label, `SubjectConfig.scale`, whether the true height is stated."""
VIDEOS = ("runner_pan.mp4", "walker_follow.mp4", "dribble_handheld.mp4", "walker_crowd_handheld.avi",
          "lady_running_handheld.mp4", "taiji_static.mp4", "juggle_static.mp4")


def bone_error_mm(body, shape, truth_lengths) -> float:
    return float(np.mean(np.abs(rest_bone_lengths(body, shape, SKELETON_BONES) - truth_lengths)) * 1000.0)


def synthetic_rows(clips: tuple[str, ...], seeds: list[int], noise: LandmarkNoiseConfig, config: SubjectConfig
                   ) -> list[dict]:
    body = load_body()
    zero = np.zeros(body.num_shape)
    rows = []
    for name in clips:
        clip = load_mocap_clip(mocap_root() / name)
        seg = segments(clip, FPS, "trimmed")[0]
        truth = build_ground_truth(clip, FPS, seg.start, seg.length, body)
        truth_len = rest_bone_lengths(body, truth.body_shape, SKELETON_BONES)
        height = body.height(truth.body_shape)
        scaled = rest_bone_lengths(body, zero) * height / body.height(zero)  # the fit's mean body at a given height
        row = {"clip": name, "truth_height_m": height, "zero_mm": bone_error_mm(body, zero, truth_len),
               "zero_height_err_mm": abs(body.height(zero) - height) * 1000.0,
               "zero at stated height_mm": float(np.mean(np.abs(scaled - truth_len)) * 1000.0),
               "zero at stated height_height_err_mm": 0.0}
        for label, scale, stated in MODES:
            errs, herrs = [], []
            for seed in seeds:
                rng = stream(seed, clip.name, seg.start, "landmarks")
                joints, vis = corrupt_landmarks(truth.joints_world, height, FPS, noise, rng)
                lengths, counts = robust_lengths(joint_bone_lengths(joints, vis, config.min_visibility),
                                                 config.min_frames)
                cfg = SubjectConfig(**{**config.__dict__, "scale": scale})
                est = fit_subject(lengths, body, cfg, height if stated else None, counts)
                errs.append(bone_error_mm(body, est.shape, truth_len))
                herrs.append(abs(est.height_m - height) * 1000.0)
            row[f"{label}_mm"] = float(np.mean(errs))
            row[f"{label}_height_err_mm"] = float(np.mean(herrs))
        rows.append(row)
        print(f"  {name}: zero {row['zero_mm']:.1f} mm, " + ", ".join(
            f"{label} {row[label + '_mm']:.1f} mm" for label, _, _ in MODES), file=sys.stderr, flush=True)
    return rows


def video_landmarks(path: Path, seconds: float, cache: Path) -> tuple[np.ndarray, np.ndarray]:
    """(T, 33, 3) world landmarks and (T, 33) visibilities of the clip's first `seconds`, cached as npz."""
    out = cache / f"{path.stem}_{seconds:g}s.npz"
    if out.is_file():
        data = np.load(out)
        return data["world"], data["visibility"]
    from diffopt_core.video.decode import DecodeConfig, iter_frames, output_fps, probe_video
    from diffopt_core.video.keypoints import PoseConfig, PoseEstimator

    info = probe_video(path)
    decode = DecodeConfig(end_s=min(seconds, info.duration_s - 1e-3))
    worlds, vis = [], []
    with PoseEstimator(PoseConfig(), info.image_size, output_fps(info, decode)) as pose:
        for frame in iter_frames(path, decode, info):
            img, world, _ = pose.process(frame.image)
            worlds.append(world)
            vis.append(img[:, 2])
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(out, world=np.stack(worlds), visibility=np.stack(vis))
    return np.stack(worlds), np.stack(vis)


def video_rows(videos: list[str], seconds: float, cache: Path, config: SubjectConfig) -> list[dict]:
    from diffopt_core.video.subject import estimate_subject

    body = load_body()
    rows = []
    for name in videos:
        world, vis = video_landmarks(mocap_root().parent / "videos" / name, seconds, cache)
        T = world.shape[0]
        full = estimate_subject(world, vis, body, config)
        halves = [estimate_subject(world[s], vis[s], body, config) for s in (slice(0, T // 2), slice(T // 2, T))]
        prop = estimate_subject(world, vis, body, SubjectConfig(**{**config.__dict__, "scale": "proportions"}))
        la, lb = (rest_bone_lengths(body, h.shape, SKELETON_BONES) for h in halves)
        resid = {k: v["residual_mm"] for k, v in full.bones.items() if v["residual_mm"] is not None}
        worst = max(resid, key=lambda k: abs(resid[k])) if resid else None
        rows.append({
            "video": name, "frames": T, "bones_measured": len(resid),
            "min_bone_frames": min((v["frames"] for v in full.bones.values()), default=0),
            "height_m": full.height_m, "height_halves_m": [h.height_m for h in halves],
            "halves_bone_diff_mm": float(np.mean(np.abs(la - lb)) * 1000.0),
            "halves_height_diff_mm": abs(halves[0].height_m - halves[1].height_m) * 1000.0,
            "vs_zero_mm": bone_error_mm(body, np.zeros(body.num_shape), rest_bone_lengths(body, full.shape)),
            "proportions_vs_metric_mm": bone_error_mm(body, prop.shape, rest_bone_lengths(body, full.shape)),
            "fit_rms_mm": full.rms_mm, "worst_bone": worst, "worst_residual_mm": resid.get(worst),
            "shape": [float(c) for c in full.shape]})
        r = rows[-1]
        print(f"  {name}: {T} frames, height {r['height_m']:.3f} m, halves differ by {r['halves_bone_diff_mm']:.1f} "
              f"mm/bone", file=sys.stderr, flush=True)
    return rows


def fit_rows(videos: list[str], seconds: float, cache: Path) -> list[dict]:
    import dataclasses

    from real_videos import physics

    from diffopt_core.fit import fit, fit_preset
    from diffopt_core.io.bundle import load_bundle, save_bundle
    from diffopt_core.prior import load_default_prior
    from diffopt_core.video.track import track_video

    prior = load_default_prior()
    rows = []
    for name in videos:
        path = cache / f"{Path(name).stem}_{seconds:g}s_bundle.npz"
        if not path.is_file():
            cache.mkdir(parents=True, exist_ok=True)
            save_bundle(track_video(mocap_root().parent / "videos" / name, trim_end_s=seconds), path)
        bundle = load_bundle(path)
        row = {"video": name, "frames": bundle.num_frames}
        for label, b in (("estimate", bundle), ("zero", dataclasses.replace(bundle, body_shape=None))):
            result = fit(b, fit_preset("fast"), prior)
            phys = physics(result.motion)
            row[label] = {"reprojection_px": result.report["reprojection_px"], "skate_ms": phys["skate_ms"],
                          "ankle_low_m": phys["ankle_low_m"], "path_m": phys["path_m"],
                          "head_joint_height_m": float(result.motion.rest_joints[:, 1].max())}
        rows.append(row)
        print(f"  {name}: reprojection {row['estimate']['reprojection_px']:.2f} px with the estimate, "
              f"{row['zero']['reprojection_px']:.2f} px with the zero shape", file=sys.stderr, flush=True)
    return rows


def print_fit_table(rows: list[dict]) -> None:
    print()
    print("| video | frames | reprojection px, estimate / zero | skate m/s, estimate / zero | lowest ankle m, estimate "
          "/ zero | pelvis path m, estimate / zero | head joint height m, estimate / zero |")
    print("|---|---:|---|---|---|---|---|")
    for r in rows:
        e, z = r["estimate"], r["zero"]
        print(f"| {r['video']} | {r['frames']} | {e['reprojection_px']:.2f} / {z['reprojection_px']:.2f} | "
              f"{e['skate_ms']:.2f} / {z['skate_ms']:.2f} | {e['ankle_low_m']:.3f} / {z['ankle_low_m']:.3f} | "
              f"{e['path_m']:.2f} / {z['path_m']:.2f} | {e['head_joint_height_m']:.3f} / "
              f"{z['head_joint_height_m']:.3f} |")


def print_tables(synth: list[dict], videos: list[dict]) -> None:
    if synth:
        labels = ["zero at stated height", *(m[0] for m in MODES)]
        print("| clip | truth height m | zero shape | zero shape scaled to the true height | "
              + " | ".join(f"estimate, {lb}" for lb in labels[1:]) + " |")
        print("|---|---:|---:|" + "---:|" * len(labels))
        for r in synth:
            print(f"| `{r['clip']}` | {r['truth_height_m']:.3f} | {r['zero_mm']:.1f} | "
                  + " | ".join(f"{r[lb + '_mm']:.1f}" for lb in labels) + " |")
        mean = {k: np.mean([r[k] for r in synth]) for k in synth[0] if k.endswith("_mm")}
        print("| **mean per-bone error, mm** | | **{:.1f}** | ".format(mean["zero_mm"])
              + " | ".join(f"**{mean[lb + '_mm']:.1f}**" for lb in labels) + " |")
        print("| mean height error, mm | | {:.0f} | ".format(mean["zero_height_err_mm"])
              + " | ".join(f"{mean[lb + '_height_err_mm']:.0f}" for lb in labels) + " |")
    if videos:
        print()
        print("| video | frames | bones measured | height m (halves) | halves differ, mm per bone | halves' heights "
              "differ, mm | estimate vs zero shape, mm per bone | 1.70 m-proportions vs metric, mm per bone | fit RMS mm "
              "| worst bone (residual mm) |")
        print("|---|---:|---:|---|---:|---:|---:|---:|---:|---|")
        for r in videos:
            hh = ", ".join(f"{h:.3f}" for h in r["height_halves_m"])
            worst = f"{r['worst_bone']} ({r['worst_residual_mm']:+.0f})" if r["worst_bone"] else "-"
            print(f"| {r['video']} | {r['frames']} | {r['bones_measured']} | {r['height_m']:.3f} ({hh}) | "
                  f"{r['halves_bone_diff_mm']:.1f} | {r['halves_height_diff_mm']:.0f} | {r['vs_zero_mm']:.1f} | "
                  f"{r['proportions_vs_metric_mm']:.1f} | {r['fit_rms_mm']:.1f} | {worst} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--validation", action="store_true",
                    help="part (a) on the five validation clips of scale_init.py instead of the held-out clips")
    ap.add_argument("--length-sigma-m", type=float, default=None, help="override SubjectConfig.length_sigma_m")
    ap.add_argument("--no-synthetic", action="store_true", help="skip part (a)")
    ap.add_argument("--videos", nargs="*", default=None, metavar="NAME",
                    help="run part (b) on these videos (no names: all seven)")
    ap.add_argument("--seconds", type=float, default=6.0, help="length of each video used in part (b)")
    ap.add_argument("--cache", type=Path, default=Path("runs/shape_landmarks"), help="landmark cache folder")
    ap.add_argument("--fits", nargs="+", default=None, metavar="NAME", help="part (c) on these videos")
    ap.add_argument("--fit-seconds", type=float, default=4.0, help="length of each video fitted in part (c)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    config = SubjectConfig(**({} if args.length_sigma_m is None else {"length_sigma_m": args.length_sigma_m}))
    clips = VALIDATION_CLIPS if args.validation else TRIMMED_CLIPS
    synth = [] if args.no_synthetic else synthetic_rows(clips, args.seeds, LandmarkNoiseConfig(), config)
    videos = [] if args.videos is None else video_rows(args.videos or list(VIDEOS), args.seconds, args.cache, config)
    fits = [] if args.fits is None else fit_rows(args.fits, args.fit_seconds, args.cache)
    print_tables(synth, videos)
    if fits:
        print_fit_table(fits)
    if args.json:
        args.json.write_text(json.dumps({"synthetic": synth, "videos": videos, "fits": fits, "seeds": args.seeds,
                                         "noise": LandmarkNoiseConfig().__dict__, "config": config.__dict__},
                                        indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

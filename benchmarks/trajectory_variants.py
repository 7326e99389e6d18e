"""Choose the body-path start and the foot lock by measurement, on held-out clips that are not benchmark clips.

    python benchmarks/trajectory_variants.py --variants init init-body fit fit-no-contact --seeds 0 1 2
    python benchmarks/trajectory_variants.py --camera pan --variants init init-body     # VO read a follow as a pan
    python benchmarks/trajectory_variants.py --threads 1 --variants ... &   # two processes side by side

Each clip's most dynamic 100 frames (the benchmark's trimmed protocol) become an emdb-like scenario per seed. With
`--camera pan` every camera centre is replaced by the first one (R kept): what visual odometry gives when it
reads a follow shot as a pan, with no trust array to say so. Prints a Markdown table of the means over clips and
seeds; every row is written to `--json` as it finishes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from accuracy_clips import TRIMMED_CLIPS, UNTRIMMED_CLIPS  # noqa: E402
from diffopt_core.body.model import load_body  # noqa: E402
from diffopt_core.eval.clips import load_mocap_clip, segments  # noqa: E402
from diffopt_core.eval.scenario import make_scenario  # noqa: E402
from diffopt_core.eval.scenario_config import scenario_preset  # noqa: E402
from diffopt_core.eval.score import score_motion  # noqa: E402
from diffopt_core.fit import fit, fit_preset, initial_motion  # noqa: E402
from diffopt_core.odometer import load_default_odometer  # noqa: E402
from diffopt_core.prior import SDSConfig, load_default_prior, load_prior  # noqa: E402
from diffopt_core.prior.dataset import is_held_out  # noqa: E402
from diffopt_core.runtime import set_threads  # noqa: E402

MOCAP = ROOT.parent / "shared" / "data" / "mocap"
VALIDATION_CLIPS = (
    "bandai/dataset-2/dataset-2_walk_exhausted_015.bvh.gz",
    "bandai/dataset-2/dataset-2_walk_active_017.bvh.gz",
    "bandai/dataset-2/dataset-2_walk-turn-right_youthful_006.bvh.gz",
    "bandai/dataset-2/dataset-2_walk-turn-left_elderly_031.bvh.gz",
    "bandai/dataset-2/dataset-2_run_exhausted_017.bvh.gz",
)
"""Held out from the prior and the odometer (`prior.dataset.is_held_out`) and not in `accuracy_clips.py`."""
LOCOMOTION = ("walk", "run", "jog", "dash", "step", "guide", "kick", "skip")


def wide_clips() -> list[str]:
    """Every held-out Bandai clip whose name says it travels (walks, runs, steps...), less the benchmark's clips and
    VALIDATION_CLIPS: 50 clips, a start-only check too wide to fit every variant on."""
    taken = {Path(c).name for c in (*TRIMMED_CLIPS, *UNTRIMMED_CLIPS, *VALIDATION_CLIPS)}
    names = sorted(str(p.relative_to(MOCAP)) for p in MOCAP.glob("bandai/dataset-*/*.bvh.gz"))
    return [n for n in names if is_held_out(Path(n).name.split(".")[0], 0.05) and Path(n).name not in taken
            and any(w in Path(n).name for w in LOCOMOTION)]


VARIANTS: dict[str, tuple[str, dict]] = {
    "init": ("init", {"start": "heuristic"}),
    "init-body": ("init", {}),
    "init-body-anchor-1e-2": ("init", {"path": {"anchor": 1e-2}}),
    "init-body-anchor-1e-4": ("init", {"path": {"anchor": 1e-4}}),
    "init-body-no-heading": ("init", {"path": {"heading_from_travel": False}}),
    "init-body-heading": ("init", {"path": {"heading_from_travel": True}}),
    "init-body-no-blend": ("init", {"path": {"blend_max_speed_ms": 0.0}}),
    "init-body-blend-walks": ("init", {"path": {"blend_max_speed_ms": 1.4, "blend_body_weight": 0.5}}),
    "init-body-heading-no-blend": ("init", {"path": {"heading_from_travel": True, "blend_max_speed_ms": 0.0}}),
    "init-body-heading-gain-0.4": ("init", {"path": {"heading_from_travel": True, "heading_gain": 0.4}}),
    "init-body-heading-gain-0.55": ("init", {"path": {"heading_from_travel": True, "heading_gain": 0.55}}),
    "init-body-heading-gain-1": ("init", {"path": {"heading_from_travel": True, "heading_gain": 1.0}}),
    "fit": ("fit", {}),
    "fit-no-heading": ("fit", {"path": {"heading_from_travel": False}}),
    "fit-no-blend": ("fit", {"path": {"blend_max_speed_ms": 0.0}}),
    "fit-heading-no-blend": ("fit", {"path": {"heading_from_travel": True, "blend_max_speed_ms": 0.0}}),
    "fit-heading": ("fit", {"path": {"heading_from_travel": True}}),
    "fit-heading-gain-1": ("fit", {"path": {"heading_from_travel": True, "heading_gain": 1.0}}),
    "fit-heuristic-start": ("fit", {"start": "heuristic"}),
    "fit-no-contact": ("fit", {"foot_lock": "off"}),
    "fit-strict": ("fit", {"foot_lock": "strict"}),
    "fit-lock-stage3": ("fit", {"foot_lock_in_guidance": False}),
    "fit-lock-both": ("fit", {"foot_lock_in_guidance": True}),
    "fit-contact-x0.1": ("fit", {"weights": {"contact_velocity": 0.01, "contact_height": 1.0,
                                             "floor_penetration": 1.0}}),
    "fit-contact-x10": ("fit", {"weights": {"contact_velocity": 1.0, "contact_height": 100.0,
                                            "floor_penetration": 100.0}}),
    "fit-no-mdm": ("fit", {"use_prior": False}),
    "fit-heading-vel-0.1": ("fit", {"weights": {"heading_velocity": 0.1}}),
    "fit-heading-vel-1": ("fit", {"weights": {"heading_velocity": 1.0}}),
    "fit-contact-vel-1": ("fit", {"weights": {"contact_velocity": 1.0}}),
    "fit-trans-anchor-0.1": ("fit", {"weights": {"warmup_trans": 0.1}}),
    "fit-trans-anchor-0.01": ("fit", {"weights": {"warmup_trans": 0.01}}),
    "fit-no-contact-trans-anchor-0.1": ("fit", {"foot_lock": "off", "weights": {"warmup_trans": 0.1}}),
    "fit-anchor-scale": ("fit", {"anchor_follows_scale": True}),
    "fit-anchor-scale-camera-reg-10": ("fit", {"anchor_follows_scale": True, "weights": {"camera_reg": 10.0}}),
    "fit-camera-reg-10": ("fit", {"weights": {"camera_reg": 10.0}}),
    "fit-camera-centre": ("fit", {"camera_bias_on": "centre"}),
    "fit-blend-walks": ("fit", {"path": {"blend_max_speed_ms": 1.4, "blend_body_weight": 0.5}}),
    "fit-anchor-scale-trans-anchor-0.1": ("fit", {"anchor_follows_scale": True, "weights": {"warmup_trans": 0.1}}),
    "fit-anchor-scale-sds-anneal": ("fit", {"anchor_follows_scale": True, "sds": {"schedule": "anneal"}}),
    # "sds" keys set the prior's SDSConfig (diffopt_core.prior.sds) for that variant, the rest the FitConfig
    "fit-sds-anneal": ("fit", {"sds": {"schedule": "anneal"}}),
    "fit-sds-anneal-200-950": ("fit", {"sds": {"schedule": "anneal", "t_min": 200, "anneal_band": 200}}),
    "fit-sds-200-950": ("fit", {"sds": {"t_min": 200}}),
    "fit-sds-sigma": ("fit", {"sds": {"weighting": "sigma"}}),
    "fit-sds-4-windows": ("fit", {"sds": {"windows_per_step": 4}}),
    "fit-sds-ddim-4": ("fit", {"sds": {"ddim_steps": 4}}),
    "fit-sds-0.3": ("fit", {"weights": {"sds": 0.3}}),
    "fit-sds-no-root": ("fit", {"sds": {"blocks": ("local", "velocity", "contact")}}),
    "fit-sds-no-contact": ("fit", {"sds": {"blocks": ("root", "local", "velocity")}}),
    "fit-no-finetune": ("fit", {"skip_finetune": True}),
    "fit-guidance-anchor-all": ("fit", {"guidance_root_anchor": 1.0}),
    "fit-no-finetune-guidance-anchor-all": ("fit", {"skip_finetune": True, "guidance_root_anchor": 1.0}),
    "fit-guidance-anchor-0.1": ("fit", {"guidance_root_anchor": 0.1}),
    "fit-no-finetune-guidance-anchor-0.1": ("fit", {"skip_finetune": True, "guidance_root_anchor": 0.1}),
    "fit-guidance-anchor-0.3": ("fit", {"guidance_root_anchor": 0.3}),
    "fit-no-finetune-guidance-anchor-0.3": ("fit", {"skip_finetune": True, "guidance_root_anchor": 0.3}),
    "fit-guidance-anchor-0.01": ("fit", {"guidance_root_anchor": 0.01}),
    "fit-no-finetune-guidance-anchor-0.01": ("fit", {"skip_finetune": True, "guidance_root_anchor": 0.01}),
}


def variant_settings(name: str) -> tuple[str, dict, SDSConfig]:
    """A variant's kind ("init" or "fit"), its FitConfig overrides (a fresh dict) and its prior's SDSConfig."""
    kind, overrides = VARIANTS[name]
    overrides = dict(overrides)
    return kind, overrides, SDSConfig(**overrides.pop("sds", {}))


METRICS = (("glamr", "g_mpjpe"), ("emdb2", "w_mpjpe100"), ("local", "pa_mpjpe"), ("emdb2", "foot_sliding"),
           ("plausibility", "foot_skating"), ("plausibility", "reprojection_px"))


def path_length(joints: np.ndarray) -> float:
    """Planar path length of the pelvis, metres."""
    return float(np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=1).sum())


def pan_camera(bundle):  # noqa: ANN001, ANN201 (TrackBundle)
    """Every camera centre moved to the first one, rotations kept."""
    C0 = -bundle.cam_R[0].T @ bundle.cam_t[0]
    return dataclasses.replace(bundle, cam_t=-np.einsum("tab,b->ta", bundle.cam_R, C0))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="+", default=["init", "init-body", "fit", "fit-no-contact"],
                    choices=list(VARIANTS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--threads", type=int, default=2, help="torch threads (1 for two processes side by side)")
    ap.add_argument("--preset", default="default", help="fit preset")
    ap.add_argument("--camera", choices=("slam", "pan"), default="slam")
    ap.add_argument("--scenario", default="emdb-like")
    ap.add_argument("--clip-set", choices=("validation", "wide"), default="validation",
                    help="VALIDATION_CLIPS, or `wide_clips()` (50 clips; meant for the init-* variants)")
    ap.add_argument("--prior", default=None, help="a prior checkpoint file (default: the shipped prior)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    set_threads(args.threads)
    prior = load_prior(args.prior) if args.prior else load_default_prior()
    body, odometer = load_body(), load_default_odometer()
    cfg = scenario_preset(args.scenario)
    rows: list[dict] = []
    clips = VALIDATION_CLIPS if args.clip_set == "validation" else wide_clips()
    for name in clips:
        clip = load_mocap_clip(MOCAP / name)
        seg = segments(clip, cfg.fps, "trimmed")[0]
        for seed in args.seeds:
            scn = make_scenario(seg.clip, cfg, seed, seg.start, seg.length, body)
            bundle = pan_camera(scn.bundle) if args.camera == "pan" else scn.bundle
            for variant in args.variants:
                kind, overrides, sds = variant_settings(variant)
                fc = fit_preset(args.preset, seed=seed, **overrides)
                t0 = time.perf_counter()
                if kind == "init":
                    motion = initial_motion(bundle, fc, body, odometer=odometer)
                else:
                    motion = fit(bundle, fc, prior.with_config(sds), body=body, odometer=odometer).motion
                m = score_motion(motion, scn, body, None, False)
                rows.append({"clip": name, "seed": seed, "variant": variant, "seconds": time.perf_counter() - t0,
                             **{k: m[f][k] for f, k in METRICS},
                             "path_ratio": path_length(motion.joints_world) / path_length(scn.truth.joints_world)})
                print(json.dumps(rows[-1]), flush=True)
                if args.json:
                    args.json.write_text(json.dumps({"args": vars(args) | {"json": str(args.json)}, "rows": rows},
                                                    indent=1))
    print(f"\n{args.camera} camera, {len(clips)} clips x seeds {args.seeds}, fit preset {args.preset}\n")
    print("| variant | " + " | ".join(k for _, k in METRICS) + " | path / truth (median) |")
    print("|---|" + "---:|" * (len(METRICS) + 1))
    for variant in args.variants:
        sel = [r for r in rows if r["variant"] == variant]
        print(f"| {variant} | " + " | ".join(f"{np.nanmean([r[k] for r in sel]):.1f}" for _, k in METRICS)
              + f" | {np.median([r['path_ratio'] for r in sel]):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

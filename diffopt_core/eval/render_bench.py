"""The rendered-video benchmark: held-out mocap filmed in Blender, then pixels -> `diffopt run`'s front-end and fit.

Per (clip, camera preset, seed): `render.render_segment` makes (or reuses) the MP4 and its truth; the video is
tracked by `video.track.track_video` with `track_config()`, exactly what `diffopt run` does (no truth is passed;
the render's focal length is the front-end's default, so no `--intrinsics` are needed); every method of
`bench.METHODS` then runs on that bundle as `diffopt bench` runs it on a synthetic one, and is scored by
`score.score_motion` against the truth (every family). The camera's own error (`camera_errors`) is reported for
the front-end's camera (the bundle's) and for each method's refined camera.
Records are appended to a JSON file after every run; a rerun skips what it holds (`--resume` is implicit).
Units: mm for the joint metrics, degrees, metres.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d

from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.errors import DiffoptError
from diffopt_core.eval.alignment import umeyama
from diffopt_core.eval.bench import METHODS, BenchConfig, fit_config_for
from diffopt_core.fit.config import replace_nested
from diffopt_core.eval.camera_path import path_length
from diffopt_core.eval.clips import Segment
from diffopt_core.eval.ground_truth import GroundTruth
from diffopt_core.eval.render import CAMERA_PRESETS, RenderConfig, RenderedClip, render_segment
from diffopt_core.eval.scenario import Scenario, TrueCamera
from diffopt_core.eval.scenario_config import ScenarioConfig
from diffopt_core.eval.score import score_motion, truth_vertices
from diffopt_core.geometry.arrays import project_points
from diffopt_core.io.bundle import TrackBundle, load_bundle, save_bundle
from diffopt_core.prior.interface import MotionPrior

FRONT_END = "front-end camera"
"""The record name of the bundle's own camera (no method: what visual odometry and the floor gave)."""


@dataclass(frozen=True)
class RenderBenchConfig:
    """One rendered-benchmark run."""

    presets: tuple[str, ...] = ("static", "follow", "pan")
    """Camera presets (`render.CAMERA_PRESETS`)."""
    seeds: tuple[int, ...] = (0,)
    """Render seeds (camera shake, textures) and fit seeds."""
    methods: tuple[str, ...] = ("init", "init-body", "diffopt", "no-mdm")
    """Methods from `bench.METHODS`."""
    frames: int = 60
    """Frames per clip: the most dynamic window of this length (the bench's `trimmed` choice)."""
    fit_preset: str = "fast"
    """FitConfig preset of the optimising methods."""
    with_vertices: bool = False
    """Compute MPVPE / G-MPVPE."""
    fit_overrides: dict = field(default_factory=dict)
    """Nested FitConfig overrides on top of every method's config (a variant of the fit, measured on pixels)."""

    def bench_config(self) -> BenchConfig:
        return BenchConfig(seeds=self.seeds, methods=self.methods, max_frames=self.frames,
                           fit_preset=self.fit_preset, with_vertices=self.with_vertices)


def camera_errors(R_pred: np.ndarray, t_pred: np.ndarray, truth: TrueCamera, fps: float = 30.0) -> dict[str, float]:
    """How far a recovered camera is from the true one, in any world.

    rot_deg: mean angle between the recovered and true rotation of each frame relative to the first (world-free).
    The centres are aligned by a similarity (Umeyama) onto the true ones: scale = recovered / true size (1/s of
    that fit), dir_deg = mean angle between aligned and true displacements from the first frame (frames where the
    true camera has moved over 10 cm), ate_m = mean centre error after the fit; path_ratio = recovered path length
    / true (both after a 0.1 s box filter, in the recovered world's units). Static true cameras: no scale or
    direction (NaN), path_m is what the recovered camera travelled.
    """
    rel_p = np.einsum("tij,kj->tik", R_pred, R_pred[0])
    rel_g = np.einsum("tij,kj->tik", truth.R, truth.R[0])
    D = np.einsum("tji,tjk->tik", rel_p, rel_g)
    angle = np.degrees(np.arccos(np.clip((np.trace(D, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)))
    c_p = -np.einsum("tji,tj->ti", R_pred, t_pred)
    c_g = truth.centres
    smooth = max(int(round(0.1 * fps)), 1)
    true_path = path_length(uniform_filter1d(c_g, smooth, axis=0))
    pred_path = path_length(uniform_filter1d(c_p, smooth, axis=0))
    out = {"rot_deg": float(angle[1:].mean()) if len(angle) > 1 else 0.0, "path_m": pred_path,
           "true_path_m": true_path, "path_ratio": float("nan"), "scale": float("nan"), "dir_deg": float("nan"),
           "ate_m": float("nan")}
    if true_path < 0.1 or np.ptp(c_p, axis=0).max() < 1e-6:
        return out
    sim = umeyama(c_p, c_g, with_scale=True)
    d_p = (c_p - c_p[0]) @ sim.rotation.T
    d_g = c_g - c_g[0]
    moved = np.linalg.norm(d_g, axis=-1) > 0.1
    cos = np.einsum("ti,ti->t", d_p, d_g) / np.maximum(np.linalg.norm(d_p, axis=-1) * np.linalg.norm(d_g, axis=-1),
                                                      1e-12)
    out.update(path_ratio=pred_path / true_path, scale=1.0 / max(sim.scale, 1e-12),
               dir_deg=float(np.degrees(np.arccos(np.clip(cos[moved], -1, 1))).mean()) if moved.any() else np.nan,
               ate_m=float(np.linalg.norm(sim.apply(c_p) - c_g, axis=-1).mean()))
    return out


def pelvis_path(joints: np.ndarray, fps: float) -> float:
    """Path length of the pelvis after a 0.1 s box filter (so jitter does not count as travel), metres."""
    return path_length(uniform_filter1d(joints[:, 0], max(int(round(0.1 * fps)), 1), axis=0))


def detection_share(bundle: TrackBundle) -> float:
    """Share of frames with a person (any keypoint with confidence > 0)."""
    return float((bundle.keypoints[..., 2].max(axis=1) > 0).mean())


def pelvis_track_error_px(bundle: TrackBundle, truth_joints: np.ndarray, camera: TrueCamera) -> float:
    """Median pixel distance between the detected hip midpoint (COCO 11, 12) and the true pelvis projected."""
    uv, _ = project_points(truth_joints[:, :1], camera.R, camera.t, camera.intrinsics)
    kp = bundle.keypoints
    ok = (kp[:, 11, 2] > 0) & (kp[:, 12, 2] > 0)
    if not ok.any():
        return float("nan")
    hips = 0.5 * (kp[:, 11, :2] + kp[:, 12, :2])
    return float(np.median(np.linalg.norm(hips[ok] - uv[ok, 0], axis=-1)))


def front_end_errors(bundle: TrackBundle, truth_joints: np.ndarray, truth_rotmats: np.ndarray,
                     camera: TrueCamera) -> dict[str, float]:
    """What the front-end's person start gets wrong, in the true camera's frame (no world involved).

    depth_ratio: median of the start's pelvis depth (`init_root_cam` z) / the true pelvis depth (MediaPipe's
    metric body size sets it); root_deg: median angle between the bundle's camera-frame root orientation and the
    true one (`R_cam_from_world @ R_world_from_pelvis`); root0_deg: the same on the first frame, which the glamr
    protocol's heading alignment uses.
    """
    true_cam = np.einsum("tij,tj->ti", camera.R, truth_joints[:, 0]) + camera.t
    out = {"depth_ratio": float("nan"), "root_deg": float("nan"), "root0_deg": float("nan")}
    if bundle.init_root_cam is not None:
        out["depth_ratio"] = float(np.median(bundle.init_root_cam[:, 2] / true_cam[:, 2]))
    R_true = np.einsum("tij,tjk->tik", camera.R, truth_rotmats[:, 0])
    D = np.einsum("tji,tjk->tik", bundle.init_local_rotmats[:, 0], R_true)
    ang = np.degrees(np.arccos(np.clip((np.trace(D, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)))
    out.update(root_deg=float(np.median(ang)), root0_deg=float(ang[0]))
    return out


def track_rendered(rendered: RenderedClip) -> tuple[TrackBundle, dict]:
    """The video through the front-end as `diffopt run` calls it (cached as bundle.npz beside the video)."""
    from diffopt_core.video.track import track_config, track_video_detailed

    path, info_path = rendered.folder / "bundle.npz", rendered.folder / "track.json"
    if path.is_file() and info_path.is_file():
        info = json.loads(info_path.read_text())
        if info.get("video_sha256") == rendered.sha256:
            return load_bundle(path), info
    t0 = time.perf_counter()
    result = track_video_detailed(rendered.video, track_config())
    info = {"video_sha256": rendered.sha256, "track_s": time.perf_counter() - t0, "summary": result.summary()}
    save_bundle(result.bundle, path)
    info_path.write_text(json.dumps(info, indent=1, default=float))
    return result.bundle, info


def scenario_of(truth: GroundTruth, camera: TrueCamera, bundle: TrackBundle, preset: str, seed: int) -> Scenario:
    """A Scenario for `score_motion`: the rendered truth and camera, the tracked bundle (its real detections)."""
    uv, _ = project_points(truth.joints_world, camera.R, camera.t, camera.intrinsics)
    return Scenario(name=f"{truth.clip}@{truth.start}+{truth.num_frames}:{preset}",
                    bundle=bundle, truth=truth, camera=camera, keypoints_true=uv,
                    person_px=np.zeros(truth.num_frames),
                    config=ScenarioConfig(name=f"render-{preset}", camera=CAMERA_PRESETS[preset]), seed=seed)


def run_one(segment: Segment, preset: str, seed: int, cfg: RenderBenchConfig, rcfg: RenderConfig, cache: Path,
            prior: MotionPrior | None, done: set[tuple], emit: Callable[[dict], None],
            body: CanonicalBody, log: Callable[[str], None]) -> None:
    """Render, track and run every method not in `done` on one (segment, preset, seed); `emit` each record."""
    from diffopt_core.fit import fit, initial_motion
    from diffopt_core.odometer import load_default_odometer

    t0 = time.perf_counter()
    rendered = render_segment(segment, preset, seed, cache, rcfg, body)
    bundle, info = track_rendered(rendered)
    base = {"clip": segment.clip.name, "segment": f"@{segment.start}+{segment.length}", "preset": preset,
            "seed": seed, "video_sha256": rendered.sha256, "render_fps": rendered.meta["render_fps"],
            "render_wall_s": rendered.meta["wall_s"], "track_s": info["track_s"],
            "detected": detection_share(bundle), "camera_class": info["summary"].get("camera_motion"),
            "pelvis_px": pelvis_track_error_px(bundle, rendered.truth.joints_world, rendered.camera),
            "true_pelvis_path_m": pelvis_path(rendered.truth.joints_world, rcfg.fps),
            **front_end_errors(bundle, rendered.truth.joints_world, rendered.truth.global_rotmats, rendered.camera)}
    log(f"{base['clip']} {preset} seed={seed}: rendered ({rendered.meta['render_fps']:.2f} fps), detected "
        f"{base['detected']:.0%}, hip-pelvis {base['pelvis_px']:.1f} px, prep {time.perf_counter() - t0:.0f} s")
    if (segment.clip.name, preset, seed, FRONT_END) not in done:
        emit({**base, "method": FRONT_END, "camera": camera_errors(bundle.cam_R, bundle.cam_t, rendered.camera),
              "metrics": None, "seconds": 0.0, "error": None})
    if bundle.num_frames != rendered.truth.num_frames:
        raise DiffoptError(f"tracked {bundle.num_frames} frames, rendered {rendered.truth.num_frames}")
    scn = scenario_of(rendered.truth, rendered.camera, bundle, preset, seed)
    gt_v = truth_vertices(scn, body) if cfg.with_vertices else None
    bcfg = cfg.bench_config()
    for method in cfg.methods:
        if (segment.clip.name, preset, seed, method) in done:
            continue
        t1 = time.perf_counter()
        rec = {**base, "method": method, "metrics": None, "camera": None, "error": None}
        try:
            fc = fit_config_for(method, bcfg, seed)
            if cfg.fit_overrides:
                fc = replace_nested(fc, cfg.fit_overrides)
            if METHODS[method] is None:
                motion = initial_motion(bundle, fc, odometer=load_default_odometer() if method == "init-body"
                                        else None)
            else:
                motion = fit(bundle, fc, prior, body=body).motion
            rec["metrics"] = score_motion(motion, scn, body, gt_v, cfg.with_vertices)
            rec["camera"] = camera_errors(motion.cam_R, motion.cam_t, rendered.camera)
            rec["pelvis_path_m"] = pelvis_path(motion.joints_world, motion.fps)
            rec["prior_used"] = bool(motion.prior_used)
        except DiffoptError as exc:
            rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["seconds"] = time.perf_counter() - t1
        emit(rec)
        g = rec["metrics"]["glamr"]["g_mpjpe"] if rec["metrics"] else float("nan")
        log(f"  {method}: G-MPJPE {g:.1f} mm, {rec['seconds']:.0f} s" + (f" FAILED {rec['error']}"
                                                                          if rec["error"] else ""))


def load_records(path: Path | None) -> tuple[list[dict], dict]:
    if path is None or not Path(path).is_file():
        return [], {}
    doc = json.loads(Path(path).read_text())
    return list(doc.get("records", [])), dict(doc.get("meta", {}))


def merge_records(groups: list[list[dict]]) -> list[dict]:
    """Records of several result files, the first of each (clip, preset, seed, method) kept (files that ran other
    methods on the same videos each hold the front-end camera's record)."""
    seen: set[tuple] = set()
    out = []
    for r in (r for g in groups for r in g):
        key = (r["clip"], r["preset"], r["seed"], r["method"])
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out


def save_records(path: Path, records: list[dict], meta: dict) -> None:
    from diffopt_core.io.atomic import write_atomic

    def nan_to_none(x):  # type: ignore[no-untyped-def]
        if isinstance(x, float) and not np.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: nan_to_none(v) for k, v in x.items()}
        if isinstance(x, list):
            return [nan_to_none(v) for v in x]
        return x

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"meta": meta, "records": nan_to_none(records)}, indent=1, default=float)
    write_atomic(path, lambda p: p.write_text(text))


def config_dict(cfg: RenderBenchConfig, rcfg: RenderConfig) -> dict:
    return {"bench": asdict(cfg), "render": asdict(rcfg)}


def run_render_bench(clip_paths: list[str], cfg: RenderBenchConfig, rcfg: RenderConfig, cache: Path,
                     json_path: Path | None, prior: MotionPrior | None, meta: dict,
                     log: Callable[[str], None] = lambda s: None) -> list[dict]:
    """Every clip x preset x seed x method; records saved to `json_path` after each, finished ones skipped."""
    from diffopt_core.eval.clips import load_mocap_clip, segments

    body = load_body()
    records, old_meta = load_records(json_path)
    if records and old_meta.get("config") != json.loads(json.dumps(config_dict(cfg, rcfg))):
        raise DiffoptError(f"{json_path} was written by another configuration; use a new --json path")
    records = [r for r in records if r.get("error") is None]
    done = {(r["clip"], r["preset"], r["seed"], r["method"]) for r in records}
    t0 = time.perf_counter() - float(old_meta.get("wall_s", 0.0))
    meta = {**meta, "config": config_dict(cfg, rcfg)}

    def emit(rec: dict) -> None:
        records.append(rec)
        if json_path is not None:
            save_records(json_path, records, {**meta, "wall_s": time.perf_counter() - t0})

    for path in clip_paths:
        clip = load_mocap_clip(path)
        seg = segments(clip, rcfg.fps, "trimmed", trimmed_len=cfg.frames)[0]
        for seed in cfg.seeds:
            for preset in cfg.presets:
                want = {m for m in (FRONT_END, *cfg.methods)}
                if all((clip.name, preset, seed, m) in done for m in want):
                    continue
                t1 = time.perf_counter()
                try:
                    run_one(seg, preset, seed, cfg, rcfg, cache, prior, done, emit, body, log)
                except DiffoptError as exc:
                    log(f"{clip.name} {preset} seed={seed}: FAILED {type(exc).__name__}: {exc}")
                    emit({"clip": clip.name, "preset": preset, "seed": seed, "method": "render", "metrics": None,
                          "camera": None, "seconds": time.perf_counter() - t1,
                          "error": f"{type(exc).__name__}: {exc}"})
                log(f"{clip.name} {preset} seed={seed}: {time.perf_counter() - t1:.0f} s wall")
    if json_path is not None:
        save_records(json_path, records, {**meta, "wall_s": time.perf_counter() - t0, "complete": True})
    return records


# --- tables ---------------------------------------------------------------------------------------------------

METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("MPJPE", "local", "mpjpe"), ("PA-MPJPE", "local", "pa_mpjpe"), ("G-MPJPE", "glamr", "g_mpjpe"),
    ("W-MPJPE100", "emdb2", "w_mpjpe100"), ("WA-MPJPE100", "emdb2", "wa_mpjpe100"), ("RTE %", "emdb2", "rte_pct"),
    ("Jitter", "emdb2", "jitter_10ms3"), ("FS", "emdb2", "foot_sliding"), ("Skate", "plausibility", "foot_skating"),
    ("Reproj px", "plausibility", "reprojection_px"),
)
CAMERA_COLUMNS: tuple[tuple[str, str], ...] = (("cam rot °", "rot_deg"), ("cam dir °", "dir_deg"),
                                               ("cam scale", "scale"), ("cam path ratio", "path_ratio"))


def _f(x: object, digits: int = 1) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{float(x):.{digits}f}"


def _nanmean(values: list) -> float:
    v = np.array([np.nan if x is None else float(x) for x in values], dtype=float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def per_clip_table(records: list[dict]) -> str:
    """Rows = (clip, preset, seed); the render and front-end figures, then MPJPE / G-MPJPE per method."""
    from diffopt_core.eval.tables import short_label

    methods = [m for m in METHODS if any(r["method"] == m for r in records)]
    keys = sorted({(r["clip"], r["preset"], r["seed"]) for r in records if r["method"] == FRONT_END})
    head = ["clip", "preset", "video sha256", "render fps", "wall s", "detected %", "hip px",
            *(c[0] for c in CAMERA_COLUMNS), "path ratio (pelvis, diffopt)",
            *(f"{m} MPJPE / G-MPJPE" for m in methods)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for clip, preset, seed in keys:
        rs = {r["method"]: r for r in records if (r["clip"], r["preset"], r["seed"]) == (clip, preset, seed)}
        fe = rs[FRONT_END]
        wall = fe["render_wall_s"] + fe["track_s"] + sum(r.get("seconds", 0.0) for r in rs.values())
        d = rs.get("diffopt", {})
        ratio = (d.get("pelvis_path_m") or np.nan) / max(fe["true_pelvis_path_m"], 1e-9)
        cells = [short_label(clip), f"{preset} ({seed})", fe["video_sha256"][:12], _f(fe["render_fps"], 2),
                 _f(wall, 0), _f(100 * fe["detected"], 0), _f(fe["pelvis_px"]),
                 *(_f(fe["camera"][k], 2) for _, k in CAMERA_COLUMNS), _f(ratio, 2)]
        for m in methods:
            met = (rs.get(m) or {}).get("metrics")
            cells.append(f"{_f(met['local']['mpjpe'])} / {_f(met['glamr']['g_mpjpe'])}" if met else "n/a")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_table(records: list[dict], preset: str | None = None) -> str:
    """Rows = the front-end camera and each method; columns = clip means of every metric and the camera errors."""
    rs = [r for r in records if preset is None or r["preset"] == preset]
    methods = [FRONT_END, *(m for m in METHODS if any(r["method"] == m for r in rs))]
    head = ["method", *(c[0] for c in METRIC_COLUMNS), *(c[0] for c in CAMERA_COLUMNS), "runs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods:
        mine = [r for r in rs if r["method"] == m and r.get("error") is None]
        cells = [m]
        for _, fam, key in METRIC_COLUMNS:
            cells.append(_f(_nanmean([r["metrics"][fam][key] for r in mine if r["metrics"]])) if m != FRONT_END
                         else "")
        for _, key in CAMERA_COLUMNS:
            cells.append(_f(_nanmean([r["camera"][key] for r in mine if r["camera"]]), 2))
        cells.append(str(len(mine)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(records: list[dict], meta: dict) -> str:
    """The whole report: per-clip table, then one summary per preset and over all."""
    presets = sorted({r["preset"] for r in records if r["method"] == FRONT_END})
    fps = [r["render_fps"] for r in records if r["method"] == FRONT_END]
    parts = [per_clip_table(records), ""]
    for p in presets:
        parts += [f"Means over clips, preset `{p}`:", "", summary_table(records, p), ""]
    parts += ["Means over clips and presets:", "", summary_table(records), ""]
    if fps:
        parts.append(f"Rendering: {np.mean(fps):.2f} frames/s mean ({min(fps):.2f}-{max(fps):.2f}) over "
                     f"{len(fps)} videos; wall time {meta.get('wall_s', float('nan')):.0f} s (summed over the "
                     "result files).")
    return "\n".join(parts)


def follow_checks(records: list[dict], preset: str = "follow") -> str:
    """Per clip of `preset`: the recovered path lengths against the truth, and G-MPJPE of diffopt against init."""
    from diffopt_core.eval.tables import short_label

    head = ["clip", "camera path, true m", "front-end camera path ratio", "diffopt camera path ratio",
            "pelvis path, true m", "init pelvis path ratio", "diffopt pelvis path ratio", "G-MPJPE diffopt / init"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for clip in sorted({r["clip"] for r in records if r["preset"] == preset and r["method"] == FRONT_END}):
        rs = {r["method"]: r for r in records if r["clip"] == clip and r["preset"] == preset}
        fe, d, i = rs[FRONT_END], rs.get("diffopt") or {}, rs.get("init") or {}
        true_p = fe["true_pelvis_path_m"]
        g = (d["metrics"]["glamr"]["g_mpjpe"] / i["metrics"]["glamr"]["g_mpjpe"]
             if d.get("metrics") and i.get("metrics") else float("nan"))
        lines.append("| " + " | ".join([
            short_label(clip), _f(fe["camera"]["true_path_m"], 2), _f(fe["camera"]["path_ratio"], 2),
            _f((d.get("camera") or {}).get("path_ratio"), 2), _f(true_p, 2),
            _f((i.get("pelvis_path_m") or np.nan) / true_p, 2), _f((d.get("pelvis_path_m") or np.nan) / true_p, 2),
            _f(g, 2)]) + " |")
    return "\n".join(lines)


def compare_table(records: list[dict], synthetic: dict, methods: tuple[str, ...] = ("init", "diffopt")) -> str:
    """Per clip: MPJPE / G-MPJPE of `methods` on the synthetic-input bench (a `diffopt bench` JSON of the same
    segments) beside the rendered bench, one column per camera preset."""
    from diffopt_core.eval.tables import short_label

    presets = sorted({r["preset"] for r in records if r["method"] == FRONT_END})
    head = ["clip", "method", "synthetic (emdb-like)", *(f"rendered {p}" for p in presets)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for clip in sorted({r["clip"] for r in records if r["method"] == FRONT_END}):
        for m in methods:
            s = (synthetic.get(clip) or {}).get(m) or {}
            cells = [short_label(clip), m,
                     f"{_f(s.get('local', {}).get('mpjpe'))} / {_f(s.get('glamr', {}).get('g_mpjpe'))}" if s else "n/a"]
            for p in presets:
                r = next((r for r in records if (r["clip"], r["preset"], r["method"]) == (clip, p, m)), None)
                met = (r or {}).get("metrics")
                cells.append(f"{_f(met['local']['mpjpe'])} / {_f(met['glamr']['g_mpjpe'])}" if met else "n/a")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

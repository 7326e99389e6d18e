"""Input file -> track bundle -> fit -> exports: what the worker (and `diffopt run`) call for one job.

What a job may ask for is `diffopt_core.jobspec.PipelineOptions`. The input kind is told apart by content
(`jobspec.detect_input_kind`); a video goes through the video front-end (`diffopt_core.video.track`). Every
artifact is written to a temporary name in `out_dir` and renamed into place, so a reader never sees a partial file.
Progress fractions are of the whole pipeline, 0..1; times (trim) are seconds from the input's first frame.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from diffopt_core.body.canonical import BODY_MODEL_NAME
from diffopt_core.errors import CancelledError, ConfigError, DiffoptError
from diffopt_core.io.atomic import write_atomic
from diffopt_core.io.bundle import TrackBundle, load_bundle
from diffopt_core.jobspec import EXPORTS, PipelineOptions, detect_input_kind

if TYPE_CHECKING:
    from diffopt_core.fit import FitConfig
    from diffopt_core.io.bvh_writer import BvhConfig
    from diffopt_core.io.fbx import FbxConfig
    from diffopt_core.io.glb import GlbConfig
    from diffopt_core.prior import SDSConfig
    from diffopt_core.video.track import TrackConfig, TrackResult

MEDIA_TYPES = {".npz": "application/x-npz", ".glb": "model/gltf-binary", ".bvh": "application/x-bvh",
               ".fbx": "application/octet-stream", ".json": "application/json", ".png": "image/png",
               ".mp4": "video/mp4"}  # FBX has no registered media type
# Share of the progress bar each stage takes, video input / bundle input.
SPANS_VIDEO = {"track": (0.0, 0.3), "fit": (0.3, 0.9), "export": (0.9, 1.0)}
SPANS_BUNDLE = {"track": (0.0, 0.0), "fit": (0.0, 0.9), "export": (0.9, 1.0)}


@dataclass(frozen=True)
class ArtifactFile:
    """One file the pipeline wrote into `out_dir`."""

    name: str
    """File name (no directories), e.g. motion.glb."""
    path: Path
    """Where it is."""
    media_type: str
    """IANA media type."""


@dataclass(frozen=True)
class RunConfig:
    """The whole configuration of one run (track + fit + SDS + export), recorded in report.json."""

    options: PipelineOptions
    """What the job or the command line asked for (the job spec)."""
    fit: FitConfig
    """The fit: the preset with the job's foot lock and the operator's overrides applied."""
    sds: SDSConfig | None = None
    """Score distillation settings of the motion prior; None when no prior was loaded."""
    track: TrackConfig | None = None
    """The video front-end's settings; None for a bundle input."""
    glb: GlbConfig | None = None
    """The GLB exporter's settings, when a GLB or an FBX (made from the GLB) was asked for."""
    fbx: FbxConfig | None = None
    """How Blender runs for the FBX, when one was asked for."""
    bvh: BvhConfig | None = None
    """The BVH exporter's settings, when a BVH was asked for."""

    def to_dict(self) -> dict[str, Any]:
        """Every part as plain values (nested dataclasses as mappings, None for a part that did not run)."""
        return {f.name: None if (v := getattr(self, f.name)) is None else dataclasses.asdict(v)
                for f in dataclasses.fields(self)}


@dataclass
class PipelineProgress:
    """A progress report: `stage` (track, fit:<stage>, export:<name>) and the overall fraction 0..1."""

    stage: str
    fraction: float
    step: int = 0
    total: int = 0
    frames: int | None = None


def eta_seconds(elapsed_s: float, fraction: float, min_fraction: float = 0.01, min_elapsed_s: float = 2.0
                ) -> float | None:
    """Seconds left at the average rate since the start, elapsed x (1 - f) / f (the CLI's progress bar shows the
    same estimate); None while fewer than `min_fraction` of the work and `min_elapsed_s` are done (too early)."""
    if fraction < min_fraction or elapsed_s < min_elapsed_s:
        return None
    return elapsed_s * (1.0 - min(fraction, 1.0)) / fraction


def trim_bundle(bundle: TrackBundle, start_s: float | None, end_s: float | None) -> TrackBundle:
    """Frames with start_s <= t < end_s (t = index / fps); at least 2 frames must remain."""
    if start_s is None and end_s is None:
        return bundle
    T = bundle.num_frames
    first = 0 if start_s is None else int(np.ceil(start_s * bundle.fps - 1e-9))
    last = T if end_s is None else min(T, int(np.ceil(end_s * bundle.fps - 1e-9)))
    if last - first < 2:
        raise ConfigError(f"trim [{start_s}, {end_s}] s keeps {max(0, last - first)} of {T} frames at "
                          f"{bundle.fps:g} fps; at least 2 are needed")
    cut = {}
    for f in dataclasses.fields(bundle):
        value = getattr(bundle, f.name)
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == T and f.name != "body_shape":
            cut[f.name] = value[first:last]
    return dataclasses.replace(bundle, **cut)


def write_artifact(out_dir: Path, name: str, write: Callable[[Path], Any]) -> ArtifactFile:
    """Write the artifact `name` into `out_dir` atomically (`io.atomic.write_atomic`) and describe it."""
    final = write_atomic(out_dir / name, write)
    return ArtifactFile(name, final, MEDIA_TYPES.get(final.suffix, "application/octet-stream"))


def _load_input(input_path: Path, options: PipelineOptions, report: Callable[[PipelineProgress], None],
                should_cancel: Callable[[], bool], body: Any
                ) -> tuple[TrackBundle, TrackConfig | None, TrackResult | None]:
    if detect_input_kind(input_path) == "bundle":
        bundle = load_bundle(input_path)
        if options.fps is not None:
            bundle = dataclasses.replace(bundle, fps=float(options.fps))
        if options.height_m is not None:
            bundle = with_height(bundle, options.height_m, body)
        return trim_bundle(bundle, options.trim_start_s, options.trim_end_s), None, None
    from diffopt_core.video.track import track_config, track_video_detailed  # the front-end: cv2, keypoint models

    def on_track(done: int, total: int) -> None:
        if should_cancel():
            raise CancelledError("canceled during video tracking")
        report(PipelineProgress("track", done / max(total, 1), done, total, total))

    config = track_config(fps=options.fps, trim_start_s=options.trim_start_s, trim_end_s=options.trim_end_s,
                          height_m=options.height_m)
    result = track_video_detailed(input_path, config, on_progress=on_track)
    if body.name != BODY_MODEL_NAME:  # the front-end's shape is the shipped body's: estimate it on the fit's body
        from diffopt_core.video.subject import estimate_subject

        lms = result.landmarks
        subject = estimate_subject(lms.world, lms.image[..., 2], body, config.subject, options.height_m)
        result = dataclasses.replace(result, subject=subject,
                                     bundle=dataclasses.replace(result.bundle, body_shape=subject.shape))
    return result.bundle, config, result


def with_height(bundle: TrackBundle, height_m: float, body: Any) -> TrackBundle:
    """A bundle whose subject is `height_m` tall: its `body_shape`, if any, refitted to the same proportions at that
    height (`body.shape_fit.shape_at_height`), and `height_m` set (the fit's mean-body scaling without a shape)."""
    from diffopt_core.body.shape_fit import shape_at_height

    shape = None if bundle.body_shape is None else shape_at_height(body, bundle.body_shape, height_m)
    return dataclasses.replace(bundle, body_shape=shape, height_m=float(height_m))


def subject_summary(bundle: TrackBundle, body: Any, tracked: TrackResult | None = None) -> dict[str, Any]:
    """report.json's `subject`: the video's estimate (`video.subject.SubjectEstimate.summary`: height, shape,
    bone-length residuals), or for a bundle its shape and the height the fit's body gets from it."""
    if tracked is not None and tracked.subject is not None:
        return {"source": "video", **tracked.subject.summary()}
    if bundle.body_shape is not None:
        import torch

        shape = torch.as_tensor(np.asarray(bundle.body_shape[:body.num_shape], dtype=np.float64))
        return {"source": "bundle", "height_m": body.height(shape), "height_source": "body_shape",
                "body_shape": [float(c) for c in bundle.body_shape]}
    return {"source": "bundle", "body_shape": None, "height_m": bundle.height_m or body.height(None),
            "height_source": "height_m" if bundle.height_m is not None else "mean"}


def _keep_track(out_dir: Path, result: TrackResult) -> list[ArtifactFile]:
    """A video's track, kept beside the motion: bundle.npz (refit it with `diffopt fit`) and contact_sheet.png
    (the tracked keypoints on a few frames, to check the track by eye)."""
    from diffopt_core.io.bundle import save_bundle
    from diffopt_core.video.contact_sheet import write_contact_sheet

    return [write_artifact(out_dir, "bundle.npz", lambda p: save_bundle(result.bundle, p)),
            write_artifact(out_dir, "contact_sheet.png", lambda p: write_contact_sheet(p, result.previews))]


def run_pipeline(input_path: Path, out_dir: Path, options: PipelineOptions = PipelineOptions(),
                 on_progress: Callable[[PipelineProgress], None] | None = None,
                 should_cancel: Callable[[], bool] | None = None,
                 on_report: Callable[[dict], None] | None = None,
                 body_dir: Path | None = None) -> list[ArtifactFile]:
    """Run one job; returns the artifacts written into `out_dir` (motion.npz first; for a video input then its
    track, bundle.npz and contact_sheet.png, written as soon as tracking ends). `body_dir` is the folder
    of installed body assets (default `body.model.DEFAULT_BODY_DIR`).

    Raises DiffoptError subclasses for bad input (BundleError, VideoError, ConfigError) and CancelledError when
    `should_cancel()` turned true at a check point.
    """
    from diffopt_core.body.model import body_for
    from diffopt_core.fit import fit, fit_preset
    from diffopt_core.io.motion import save_motion
    from diffopt_core.odometer import load_named_odometer
    from diffopt_core.prior import SDSConfig, load_named_prior

    options.validate()
    body = body_for(options.body_model, body_dir)  # before any work: an uninstalled body fails fast
    prior = load_named_prior(options.prior, SDSConfig())  # and so does an uninstalled prior
    odometer = load_named_odometer(options.prior)
    if "fbx" in options.exports:  # and so does a missing Blender
        from diffopt_core.io.fbx import find_blender
        find_blender()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cancel = should_cancel or (lambda: False)
    spans = SPANS_VIDEO if detect_input_kind(input_path) == "video" else SPANS_BUNDLE

    def report(p: PipelineProgress) -> None:
        lo, hi = spans[p.stage.split(":")[0]]
        if on_progress is not None:
            on_progress(dataclasses.replace(p, fraction=lo + (hi - lo) * min(max(p.fraction, 0.0), 1.0)))

    bundle, track, tracked = _load_input(Path(input_path), options, report, cancel, body)
    kept = [] if tracked is None else _keep_track(out_dir, tracked)
    track_summary = None if tracked is None else tracked.summary()
    subject = subject_summary(bundle, body, tracked)
    run = export_configs(RunConfig(options=options, track=track, sds=None if prior is None else prior.config,
                                   fit=fit_preset(options.preset, **{"foot_lock": options.foot_lock,
                                                                     **options.fit_overrides})))
    frames = bundle.num_frames
    result = fit(bundle, run.fit, prior=prior,
                 on_progress=lambda p: report(PipelineProgress(f"fit:{p.stage}", p.fraction, p.step, p.total,
                                                               frames)),
                 should_cancel=cancel, body=body, odometer=odometer)
    motion = result.motion
    if on_report is not None:
        on_report(result.report)
    artifacts = [write_artifact(out_dir, "motion.npz", lambda p: save_motion(motion, p)), *kept]
    wanted = [e for e in EXPORTS if e in options.exports and e != "npz"]
    for i, export in enumerate(wanted):
        if cancel():
            raise CancelledError("canceled while writing the exports")
        report(PipelineProgress(f"export:{export}", i / len(wanted), i, len(wanted), frames))
        artifacts.extend(_export(export, motion, result.report, track_summary, out_dir, Path(input_path), run,
                                 body, subject))
    report(PipelineProgress("export:done", 1.0, len(wanted), len(wanted), frames))
    return artifacts


def export_configs(run: RunConfig) -> RunConfig:
    """`run` with the settings of the exporters its options ask for (the pipeline writes the BVH's sidecar
    itself, as an artifact of its own)."""
    changes: dict[str, Any] = {}
    if "glb" in run.options.exports or "fbx" in run.options.exports:
        from diffopt_core.io.glb import GlbConfig
        changes["glb"] = GlbConfig(rig=run.options.rig)
    if "fbx" in run.options.exports:
        from diffopt_core.io.fbx import FbxConfig
        changes["fbx"] = FbxConfig()
    if "bvh" in run.options.exports:
        from diffopt_core.io.bvh_writer import BvhConfig
        changes["bvh"] = BvhConfig(sidecar=False, rig=run.options.rig)
    return dataclasses.replace(run, **changes)


def write_report(out_dir: Path, run: RunConfig, fit_report: dict[str, Any],
                 track_summary: dict[str, Any] | None = None, subject: dict[str, Any] | None = None) -> ArtifactFile:
    """report.json, the one report of a job, `diffopt run` and `diffopt fit`: the input kind, the run's whole
    config tree (`RunConfig.to_dict`), the video track's summary (`TrackResult.summary`: camera class, share of
    frames with a person, keypoint confidence, timings; null for a bundle input), the subject's body
    (`subject_summary`: height, shape, bone-length residuals of a video's estimate) and the fit's own report."""
    doc = {"input_kind": "bundle" if run.track is None else "video", "config": run.to_dict(),
           "track": track_summary, "subject": subject, "fit": fit_report}
    text = json.dumps(doc, indent=2, sort_keys=True, default=_json_default)
    return write_artifact(Path(out_dir), "report.json", lambda p: p.write_text(text))


def _export(export: str, motion: Any, fit_report: dict, track_summary: dict | None, out_dir: Path,
            input_path: Path, run: RunConfig, body: Any, subject: dict | None = None) -> list[ArtifactFile]:
    if export == "glb":
        from diffopt_core.io.glb import body_mesh_for, export_glb
        return [write_artifact(out_dir, "motion.glb",
                               lambda p: export_glb(motion, p, body_mesh_for(motion, body), run.glb))]
    if export == "fbx":
        from diffopt_core.io.fbx import export_fbx
        from diffopt_core.io.glb import body_mesh_for
        return [write_artifact(out_dir, "motion.fbx",
                               lambda p: export_fbx(motion, p, body_mesh_for(motion, body), run.glb, run.fbx))]
    if export == "bvh":
        from diffopt_core.io.bvh_writer import bvh_metadata, export_bvh
        from diffopt_core.io.glb import body_mesh_for
        meta = json.dumps(bvh_metadata(motion, run.bvh), indent=2)  # units and axes: BVH has no place for them
        return [write_artifact(out_dir, "motion.bvh",
                               lambda p: export_bvh(motion, p, run.bvh, body_mesh_for(motion, body))),
                write_artifact(out_dir, "motion.bvh.json", lambda p: p.write_text(meta))]
    if export == "report":
        return [write_report(out_dir, run, fit_report, track_summary, subject)]
    if export == "previews":
        from diffopt_core.io.previews import plot_trajectory_png, write_overlay_video
        video = input_path if run.track is not None and run.options.trim_start_s is None else None
        return [write_artifact(out_dir, "trajectory.png", lambda p: plot_trajectory_png(motion, p)),
                write_artifact(out_dir, "overlay.mp4", lambda p: write_overlay_video(motion, p, video=video))]
    raise DiffoptError(f"unknown export {export!r}")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")

"""The benchmark runner: clips x seeds x methods on one protocol, scored with every metric family.

Methods: `init` (the bundle's own per-frame poses with the heuristic translation, `fit.initial_motion`),
`diffopt` (the full three-stage fit) and the paper's ablations, each a FitConfig override (`METHODS`).
Protocols: `trimmed` (each clip's most dynamic 100 frames, like the paper's first experiment) and `untrimmed`
(whole clips from frame 0). The fit's seed is the scenario seed, so a run is reproducible from its arguments.
Results: `results[clip][method][family][metric]` (a clip's value is the mean over seeds), plus `mean` over clips.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from diffopt_core.body.model import load_body
from diffopt_core.errors import ConfigError, DiffoptError
from diffopt_core.eval.clips import Segment, segments
from diffopt_core.eval.ground_truth import MocapClip
from diffopt_core.eval.scenario import make_scenario
from diffopt_core.eval.scenario_config import scenario_preset
from diffopt_core.eval.score import nan_metrics, score_motion, truth_vertices
from diffopt_core.fit import FitConfig, fit, fit_preset, initial_motion
from diffopt_core.fit.config import replace_nested
from diffopt_core.odometer import load_default_odometer
from diffopt_core.prior.interface import MotionPrior

METHODS: dict[str, dict[str, object] | None] = {
    "init": None,
    "init-body": None,
    "diffopt": {},
    "learnable-params": {"motion_representation": "tensors"},
    "single-stage": {"single_stage": True},
    "no-warmup": {"skip_warmup": True},
    "no-mdm": {"use_prior": False},
    "no-finetune": {"skip_finetune": True},
    "no-contact": {"foot_lock": "off"},
    "no-plant": {"plant": {"enabled": False}},
}
"""Method name -> FitConfig overrides (None: no optimisation: `init` is the heuristic start the bundle's poses give,
unchanged so that "better than the input" keeps one meaning; `init-body` is the body-odometer start)."""
PROTOCOLS = ("trimmed", "untrimmed")


@dataclass(frozen=True)
class BenchConfig:
    """One benchmark run."""

    preset: str = "emdb-like"
    """Scenario preset (`scenario_config.PRESETS`)."""
    seeds: tuple[int, ...] = (0,)
    """Scenario (and fit) seeds."""
    protocol: str = "trimmed"
    """'trimmed' (100-frame segments) or 'untrimmed' (whole clips)."""
    methods: tuple[str, ...] = tuple(METHODS)
    """Methods to run, names from METHODS."""
    max_frames: int | None = None
    """Frame budget per clip (caps each segment); None = no cap."""
    fit_preset: str = "default"
    """FitConfig preset for every optimising method."""
    iters: tuple[int, int, int] | None = None
    """Override of the stage iterations (warm-up, guidance, fine-tune), e.g. for a smoke run."""
    threads: int = 1
    """Torch threads per fit, set by the entry point that runs the benchmark (`runtime.set_threads`)."""
    with_vertices: bool = True
    """Compute MPVPE and G-MPVPE (skinning costs about 1.5 s per 100 frames per method)."""
    fit_overrides: dict = field(default_factory=dict)
    """Nested FitConfig overrides on top of every optimising method's config (a variant of the fit); `init` and
    `init-body` are left as they are."""

    def check(self) -> None:
        """Raise ConfigError on an unknown method or protocol or a bad budget."""
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise ConfigError(f"unknown method(s) {', '.join(bad)}; choose from {', '.join(METHODS)}")
        if self.protocol not in PROTOCOLS:
            raise ConfigError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}")
        if self.max_frames is not None and self.max_frames < 10:
            raise ConfigError(f"max_frames must be at least 10, got {self.max_frames}")
        if not self.seeds:
            raise ConfigError("at least one seed is needed")
        replace_nested(fit_preset(self.fit_preset), self.fit_overrides)  # an unknown option fails here, not per run


@dataclass
class RunRecord:
    """One (segment, seed, method) result."""

    clip: str
    segment: str
    seed: int
    method: str
    metrics: dict[str, dict[str, float]] | None
    seconds: float
    error: str | None = None
    prior_used: bool = False


@dataclass
class BenchResult:
    """Every record plus the per-clip and mean tables."""

    config: BenchConfig
    records: list[RunRecord] = field(default_factory=list)

    def table(self) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
        """{clip or 'mean': {method: {family: {metric: value}}}}: seed means per clip, then clip means."""
        out: dict[str, dict] = {}
        clips = sorted({r.clip for r in self.records})
        for clip in clips:
            out[clip] = {m: _mean_metrics([r for r in self.records if r.clip == clip and r.method == m],
                                         self.config.with_vertices)
                         for m in self.config.methods}
        out["mean"] = {m: _mean_dicts([out[c][m] for c in clips]) for m in self.config.methods}
        return out


def _mean_dicts(items: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """Mean of nested metric dicts; a metric that is NaN anywhere (a failure) is NaN in the mean."""
    if not items:
        return {}
    return {fam: {k: float(np.mean([d[fam][k] for d in items])) for k in items[0][fam]} for fam in items[0]}


def _mean_metrics(records: list[RunRecord], with_vertices: bool) -> dict[str, dict[str, float]]:
    """Seed mean of one clip and method; NaN where a run failed or has not run yet (a partial result)."""
    if not records:
        return nan_metrics(with_vertices)
    return _mean_dicts([r.metrics if r.metrics is not None else nan_metrics(with_vertices) for r in records])


def fit_config_for(method: str, cfg: BenchConfig, seed: int) -> FitConfig:
    """The FitConfig of `method` (for `init` it only sets the recorded config of the baseline motion)."""
    overrides = METHODS[method]
    base: dict[str, object] = {"seed": int(seed)}
    if cfg.iters is not None:
        base["iters"] = {"warmup": cfg.iters[0], "guidance": cfg.iters[1], "finetune": cfg.iters[2]}
    fc = fit_preset(cfg.fit_preset, **base, **(overrides or {}))
    return replace_nested(fc, cfg.fit_overrides) if overrides is not None and cfg.fit_overrides else fc


def run_benchmark(clips: list[MocapClip], cfg: BenchConfig, prior: MotionPrior | None,
                  log: Callable[[str], None] = lambda s: None,
                  on_record: Callable[[BenchResult], None] | None = None,
                  done: list[RunRecord] | None = None, odometer=None) -> BenchResult:  # noqa: ANN001 (BodyOdometer)
    """Run every method on every clip segment and seed; a method that fails is recorded, not fatal.

    `on_record` is called with the partial result after every run (e.g. to save progress). Records in `done` (an
    earlier, interrupted run of the same configuration) are kept and not run again. `odometer` (default: the
    shipped one) serves `init-body` and the fits.
    """
    cfg.check()
    odometer = odometer or load_default_odometer()
    scn_cfg = scenario_preset(cfg.preset)
    body = load_body()
    result = BenchResult(config=cfg, records=[r for r in done or [] if r.error is None])
    finished = {(r.segment, r.seed, r.method) for r in result.records}
    segs: list[Segment] = [s for c in clips for s in segments(c, scn_cfg.fps, cfg.protocol,
                                                              max_frames=cfg.max_frames)]
    for seed in cfg.seeds:  # seed-major: an interrupted run has covered every clip for its first seeds
        for seg in segs:
            scn = make_scenario(seg.clip, scn_cfg, seed, seg.start, seg.length, body)
            todo = [m for m in cfg.methods if (scn.name, seed, m) not in finished]
            if not todo:
                continue
            gt_v = truth_vertices(scn, body) if cfg.with_vertices else None
            for method in todo:
                t0 = time.perf_counter()
                rec = RunRecord(clip=seg.clip.name, segment=scn.name, seed=seed, method=method, metrics=None,
                                seconds=0.0)
                try:
                    fc = fit_config_for(method, cfg, seed)
                    if METHODS[method] is None:
                        motion = initial_motion(scn.bundle, fc, odometer=odometer if method == "init-body" else None)
                    else:
                        motion = fit(scn.bundle, fc, prior, odometer=odometer).motion
                    rec.prior_used = bool(motion.prior_used)
                    rec.metrics = score_motion(motion, scn, body, gt_v, cfg.with_vertices)
                except DiffoptError as exc:
                    rec.error = f"{type(exc).__name__}: {exc}"
                rec.seconds = time.perf_counter() - t0
                result.records.append(rec)
                if on_record is not None:
                    on_record(result)
                g = rec.metrics["glamr"]["g_mpjpe"] if rec.metrics else float("nan")
                log(f"{scn.name} seed={seed} {method}: G-MPJPE {g:.1f} mm, {rec.seconds:.1f} s"
                    + (f" FAILED {rec.error}" if rec.error else ""))
    return result

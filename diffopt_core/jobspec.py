"""The job spec: what one run of the pipeline may ask for, in one torch-free module.

The API's schema (`app.schemas.JobOptions`), the CLI (`diffopt run`, `diffopt fit`), the fit's presets and the
worker all take their names, limits and defaults from here, so the layers cannot drift apart
(tests/test_jobspec.py). Times are seconds from the input's first frame; frame rates are frames per second.
The input kind is told apart by content: a `.npz` track bundle is a ZIP archive, anything else is a video.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from diffopt_core.body.canonical import BODY_MODEL_NAME
from diffopt_core.errors import ConfigError

PRESETS = ("fast", "default", "best")
"""Fit iteration presets, shortest first (`fit.config.PRESET_ITERS` holds their iteration counts)."""
EXPORTS = ("npz", "glb", "fbx", "bvh", "report", "previews")
"""Artifacts a run can write, in the order they are written; `npz` (motion.npz) is always written."""
EXPORT_TOOLS = {"fbx": "blender"}
"""Exports that need an external program (on the worker's PATH), and its name: FBX is the GLB through Blender."""
DEFAULT_EXPORTS = tuple(e for e in EXPORTS if e not in EXPORT_TOOLS)
"""What a run writes unless asked otherwise: every export that needs no external program."""
FOOT_LOCK_MODES = ("off", "auto", "strict")
"""Foot contacts from the body odometer in the fit (`FitConfig.foot_lock`)."""
PRIOR_FILES = {"bandai-cmu": "prior.pt", "cmu": "prior_cmu.pt"}
"""Checkpoint file of each prior in `PRIOR_DIR`."""
PRIORS = tuple(PRIOR_FILES)
"""Motion priors, by the data they were trained on (`diffopt_core/prior/MODEL_CARD.md`): "bandai-cmu" (the default;
Bandai-Namco's part is CC BY-NC 4.0, so its output is for non-commercial use) and "cmu" (CMU's data only: any use,
not for resale)."""
PRIOR_DIR = Path(__file__).resolve().parent / "prior" / "checkpoints"
ODOMETER_FILES = {"bandai-cmu": "odometer.pt", "cmu": "odometer_cmu.pt"}
"""The body odometer trained on the same data as each prior, in `ODOMETER_DIR`: a job's `prior` chooses both, so that
a `cmu` run uses no weights learned from Bandai-Namco data."""
ODOMETER_DIR = Path(__file__).resolve().parent / "odometer" / "checkpoints"
DEFAULT_PRIOR = "bandai-cmu"
RIGS = ("canonical", "mixamo", "ue5", "unity-humanoid")
"""Skeletons the GLB, BVH and FBX exports can be written on (`io.rigs`, docs/exports.md); canonical first."""
DEFAULT_RIG = "canonical"
INPUT_KINDS = ("video", "bundle")
MAX_FPS = 240.0
"""Highest frame rate of an input, of a bundle and of an fps override."""
HEIGHT_RANGE_M = (0.5, 2.5)
"""A stated subject height (the job option `height_m`, `--height-m`, a bundle's `height_m`) lies in this range."""
ZIP_MAGIC = b"PK\x03\x04"
"""First bytes of a ZIP archive, hence of a NumPy `.npz` track bundle."""
DEFAULT_PRESET = "default"
DEFAULT_FOOT_LOCK = "auto"
DEFAULT_THREADS = 2
"""torch intra-op threads of one run, set by the entry point (the worker's `torch_threads`, the CLI's
`--threads`), not part of what a job asks for."""


@dataclass(frozen=True)
class PipelineOptions:
    """What one job asks for: the service's job options, the `diffopt run` flags."""

    preset: str = DEFAULT_PRESET
    """Fit iteration preset: one of `PRESETS`."""
    body_model: str = BODY_MODEL_NAME
    """Body model: the shipped canonical body, or a name installed in the body folder (`diffopt body list`)."""
    fps: float | None = None
    """Override of the input's frame rate, frames per second."""
    trim_start_s: float | None = None
    """Start of the processed part, seconds from the first frame."""
    trim_end_s: float | None = None
    """End of the processed part, seconds from the first frame."""
    exports: tuple[str, ...] = DEFAULT_EXPORTS
    """Artifacts to write (`EXPORTS`); motion.npz is always written."""
    foot_lock: str = DEFAULT_FOOT_LOCK
    """Foot contacts in the fit: one of `FOOT_LOCK_MODES`."""
    prior: str = DEFAULT_PRIOR
    """Motion prior of the fit's SDS term: one of `PRIORS` that is installed (`installed_priors`)."""
    rig: str = DEFAULT_RIG
    """Skeleton of the GLB, BVH and FBX exports: one of `RIGS`."""
    height_m: float | None = None
    """The subject's height in metres, if the user knows it (`HEIGHT_RANGE_M`); None = estimated from the video."""
    fit_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Nested FitConfig overrides passed to `fit_preset` (e.g. {"iters": {"warmup": 10}})."""

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], **extra: Any) -> PipelineOptions:
        """From a stored job's options (the API's `JobOptions` as JSON); missing names take the defaults here,
        unknown names are a ConfigError. `extra` sets fields the job does not carry (fit_overrides)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(raw) - names)
        if unknown:
            raise ConfigError(f"unknown job option(s) {unknown}; known: {sorted(names)}")
        values = {k: v for k, v in raw.items() if v is not None}
        if "exports" in values:
            values["exports"] = tuple(values["exports"])
        return cls(**{**values, **extra})

    def validate(self) -> None:
        """Raise ConfigError for a name or value outside the spec."""
        for name, value, allowed in (("preset", self.preset, PRESETS), ("foot_lock", self.foot_lock, FOOT_LOCK_MODES),
                                     ("rig", self.rig, RIGS), ("prior", self.prior, PRIORS)):
            if value not in allowed:
                raise ConfigError(f"unknown {name} {value!r}; choose one of {list(allowed)}")
        unknown = sorted(set(self.exports) - set(EXPORTS))
        if unknown:
            raise ConfigError(f"unknown export(s) {unknown}; choose from {list(EXPORTS)}")
        if self.fps is not None and not 0 < self.fps <= MAX_FPS:
            raise ConfigError(f"fps override {self.fps} is outside (0, {MAX_FPS:g}]")
        check_height(self.height_m)


def prior_path(name: str) -> Path:
    """Where the checkpoint of the prior `name` (one of `PRIORS`) is installed."""
    return PRIOR_DIR / PRIOR_FILES[name]


def odometer_path(name: str) -> Path:
    """Where the body odometer trained on the data of the prior `name` is installed."""
    return ODOMETER_DIR / ODOMETER_FILES[name]


def installed_priors() -> tuple[str, ...]:
    """The `PRIORS` whose prior and odometer checkpoints are both on this machine, in `PRIORS` order."""
    return tuple(name for name in PRIORS if prior_path(name).is_file() and odometer_path(name).is_file())


def prior_usable(name: str) -> bool:
    """Whether a run may ask for the prior `name`: an installed one, or the default, which may be absent (the fit
    then runs without a prior and its report says so)."""
    return name == DEFAULT_PRIOR or name in installed_priors()


def check_prior(name: str) -> None:
    """ConfigError unless `name` is one of `PRIORS` and usable (`prior_usable`); the message lists what is
    installed."""
    if name not in PRIORS:
        raise ConfigError(f"unknown prior {name!r}; choose one of {list(PRIORS)}")
    if not prior_usable(name):
        missing = [str(p) for p in (prior_path(name), odometer_path(name)) if not p.is_file()]
        raise ConfigError(f"prior {name!r} is not installed ({', '.join(missing)} missing); "
                          f"installed: {list(installed_priors())}")


def check_height(height_m: float | None) -> None:
    """ConfigError unless `height_m` is None or a number of metres within `HEIGHT_RANGE_M`."""
    lo, hi = HEIGHT_RANGE_M
    if height_m is not None and not (isinstance(height_m, (int, float)) and lo <= height_m <= hi):
        raise ConfigError(f"height {height_m} m is outside [{lo:g}, {hi:g}] m")


def parse_exports(text: str | None) -> tuple[str, ...]:
    """A comma-separated export list (a CLI flag, a form field); None means the defaults (`DEFAULT_EXPORTS`)."""
    if text is None:
        return DEFAULT_EXPORTS
    return tuple(e.strip() for e in text.split(",") if e.strip())


def kind_of_head(head: bytes) -> str:
    """`bundle` for a ZIP (npz) archive's first bytes, else `video`."""
    return "bundle" if head.startswith(ZIP_MAGIC) else "video"


def detect_input_kind(path: Path) -> str:
    """`bundle` for a ZIP (npz) archive, else `video`."""
    with Path(path).open("rb") as fh:
        return kind_of_head(fh.read(len(ZIP_MAGIC)))

"""Fit configuration: every iteration count, weight and learning rate the paper leaves open.

Defaults were chosen on the project's benchmark (docs/benchmarks.md records what was tried).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Literal

from diffopt_core.errors import ConfigError
from diffopt_core.field.motion_field import FieldConfig
from diffopt_core.fit.body_path import BodyPathConfig
from diffopt_core.fit.foot_plant import PlantConfig
from diffopt_core.jobspec import DEFAULT_FOOT_LOCK, DEFAULT_PRESET, FOOT_LOCK_MODES, PRESETS
STRICT_FACTOR = 10.0
"""`foot_lock="strict"` multiplies the contact weights by this and locks every frame the odometer calls more
likely planted than not."""


@dataclass(frozen=True)
class StageIters:
    warmup: int = 400
    """Stage 1 steps: L2 of the field to the initial poses and translation."""
    guidance: int = 300
    """Stage 2 rounds; each round is one human (SDS + articulation) step and one camera (2D) step."""
    finetune: int = 300
    """Stage 3 steps: everything, all losses."""


@dataclass(frozen=True)
class LossWeights:
    warmup_pose: float = 1.0
    """Articulation anchor ||f_theta - theta_init||^2 (6D), in every stage that uses it."""
    warmup_orient: float = 1.0
    """Root orientation anchor (6D), stages 1 and 3."""
    warmup_trans: float = 1.0
    """Root translation anchor to the heuristic x_init (m^2), stages 1 and 3."""
    sds: float = 0.1
    """Score distillation term L_Diff (stages 2 and 3). 0.3 tied on 100-frame segments and lost 15% of G-MPJPE on
    whole clips (docs/fit.md, "SDS weight 0.3, and the foot-step prior")."""
    keypoints_2d: float = 1.0
    """Geman-McClure reprojection term L_2D."""
    camera_reg: float = 1.0
    """Size and roughness of the per-frame camera biases."""
    smooth_trans: float = 0.0
    """Optional root acceleration penalty (off: the paper has none)."""
    contact_velocity: float = 0.1
    """Contact-weighted squared world speed of the foot points (m^2/s^2), stages 2 and 3 (foot lock)."""
    contact_height: float = 10.0
    """Contact-weighted squared height of the foot points above their planted height on the floor (m^2)."""
    floor_penetration: float = 10.0
    """Squared depth of any foot point below its planted height (m^2)."""
    heading_velocity: float = 0.0
    """Pelvis velocity in the heading frame against the odometer's (m^2/s^2), stages 2 and 3."""


@dataclass(frozen=True)
class FitConfig:
    seed: int = 0
    """Seeds every random draw of the fit (SDS timesteps, noise, windows); same seed, same result."""
    iters: StageIters = field(default_factory=StageIters)
    weights: LossWeights = field(default_factory=LossWeights)
    field: FieldConfig = field(default_factory=FieldConfig)
    lr_field: float = 1e-3
    """Adam learning rate of the motion field (NeMo's value)."""
    lr_camera: float = 1e-3
    """Adam learning rate of the per-frame camera biases b_R, b_t."""
    lr_camera_scale: float = 1e-2
    """Adam learning rate of the per-sequence log scales of translation and focal length."""
    camera_bias_on: Literal["translation", "centre"] = "centre"
    """What the per-frame translation bias b_t moves: the camera's centre, or its translation t (a rotation bias
    then also swings the centre about the world origin, unpenalised). On t, the fit turned the direction of travel
    of a follow camera the front-end had right to a degree by 12 degrees on rendered video (`docs/fit.md`,
    "Camera refinement")."""
    anchor_frame: Literal["camera", "world"] = "world"
    """Frame of the root orientation/translation anchors of L_warmup: the camera's (as estimated) or the world's."""
    anchor_follows_scale: bool = False
    """The world root-translation anchor follows the camera's refined translation scale: its target is the start
    path with the camera centres' part rescaled, x_init + (s_t - 1) C_start, so that the scale can move where the
    foot lock and the prior ask it to instead of being held by the anchor at the start's scale. Off: it won on
    the validation clips and lost on the held-out benchmark (`docs/fit.md`)."""
    gm_sigma_px: float = 100.0
    """Geman-McClure scale, in pixels of the normalised person box."""
    person_box_px: float = 1000.0
    """Keypoint residuals are rescaled as if the person were this many pixels tall."""
    use_prior: bool = True
    """Use the diffusion prior's SDS term when a prior is available (ablation "no-mdm": False)."""
    motion_representation: Literal["field", "tensors"] = "field"
    """"field": the neural motion field; "tensors": free per-frame parameters (ablation)."""
    single_stage: bool = False
    """Ablation: one stage of warmup + 2D + SDS losses for the sum of all iterations."""
    skip_warmup: bool = False
    """Ablation "no-warmup"."""
    skip_finetune: bool = False
    """Ablation "no-finetune"."""
    closed_form_start: bool = True
    """Before stage 1, solve the field's output layers by ridge regression to the initial motion."""
    closed_form_ridge: float = 0.1
    """Ridge strength of that solve, relative to the mean feature energy (larger = smoother start)."""
    start: Literal["heuristic", "body"] = "body"
    """"body": the path from the body odometer fused with the trusted camera (`fit.body_path`); "heuristic": the
    camera-based start (the benchmark's `init`). Without an installed odometer "body" falls back, with a warning."""
    path: BodyPathConfig = dataclasses.field(default_factory=BodyPathConfig)
    foot_lock: str = DEFAULT_FOOT_LOCK
    """Contact terms in stages 2-3 (needs the odometer's contacts), one of `jobspec.FOOT_LOCK_MODES`: off, auto
    (weights as configured) or strict."""
    guidance_root_anchor: float = 0.0
    """Weight of the root orientation and translation anchors in stage 2's human step, as a fraction of their
    `weights`: 0 anchors the articulation only (the paper's Table 1), so SDS may carry the root away while no 2D
    term watches it; 1 anchors the root as firmly as stages 1 and 3 do."""
    foot_lock_in_guidance: bool = False
    """Also lock the feet in stage 2's human step, which has no 2D term (False: stage 3 only; measured better in
    docs/fit.md, "Foot lock")."""
    foot_lock_moves_root: Literal["auto", "always", "never"] = "auto"
    """Whether the foot lock's gradient reaches the pelvis's planar position, or only its height, the articulation
    and the root's orientation (a planted foot is then held by turning the legs, and the path stays where the
    camera and the 2D term put it). "auto": never where the bundle's camera translation is metric from the floor
    (`cam_t_metric`), always otherwise. On rendered follow shots, whose floor-measured cameras are nearly exact, a
    lock that moved the path shortened it to the legs' stride as MediaPipe reads it; on SLAM cameras of uncertain
    scale it corrects the path (docs/fit.md, "The foot lock on pixels")."""
    plant: PlantConfig = dataclasses.field(default_factory=PlantConfig)
    """The foot plant after stage 3 (`fit.foot_plant`): planted feet pinned by turning the legs; off with the foot
    lock."""

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)


PRESET_ITERS: dict[str, StageIters] = dict(zip(PRESETS, (
    StageIters(warmup=150, guidance=100, finetune=100),  # fast
    StageIters(),  # default
    StageIters(warmup=1000, guidance=800, finetune=600),  # best
), strict=True))


def replace_nested(obj, overrides: dict):  # noqa: ANN001, ANN201 (any config dataclass)
    """A copy of the config dataclass `obj` with nested `overrides` ({"iters": {"warmup": 10}}); ConfigError names an
    unknown key."""
    kwargs = {}
    names = {f.name: f for f in dataclasses.fields(obj)}
    for key, value in overrides.items():
        if key not in names:
            raise ConfigError(f"unknown option '{key}' for {type(obj).__name__}; known: {sorted(names)}")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            value = replace_nested(current, value)
        elif dataclasses.is_dataclass(current):
            raise ConfigError(f"option '{key}' takes a mapping of {sorted(f.name for f in dataclasses.fields(current))}")
        kwargs[key] = value
    return dataclasses.replace(obj, **kwargs)


def fit_preset(name: str = DEFAULT_PRESET, **overrides) -> FitConfig:
    """A preset (`jobspec.PRESETS`) with nested overrides, e.g. fit_preset("fast", iters={"warmup": 10})."""
    if name not in PRESET_ITERS:
        raise ConfigError(f"unknown preset '{name}'; choose one of {sorted(PRESET_ITERS)}")
    cfg = replace_nested(FitConfig(iters=PRESET_ITERS[name]), overrides)
    for stage in ("warmup", "guidance", "finetune"):
        n = getattr(cfg.iters, stage)
        if not isinstance(n, int) or not 0 <= n <= 100_000:
            raise ConfigError(f"iters.{stage} = {n!r}; expected an integer in 0..100000")
    if cfg.motion_representation not in ("field", "tensors"):
        raise ConfigError(f"motion_representation = {cfg.motion_representation!r}; expected 'field' or 'tensors'")
    if cfg.foot_lock not in FOOT_LOCK_MODES:
        raise ConfigError(f"foot_lock = {cfg.foot_lock!r}; expected one of {', '.join(FOOT_LOCK_MODES)}")
    if not 0.0 <= cfg.guidance_root_anchor <= 100.0:
        raise ConfigError(f"guidance_root_anchor = {cfg.guidance_root_anchor!r}; expected a number in 0..100")
    if cfg.foot_lock_moves_root not in ("auto", "always", "never"):
        raise ConfigError(f"foot_lock_moves_root = {cfg.foot_lock_moves_root!r}; expected 'auto', 'always' or 'never'")
    if cfg.start not in ("heuristic", "body"):
        raise ConfigError(f"start = {cfg.start!r}; expected 'heuristic' or 'body'")
    if cfg.lr_field <= 0 or cfg.lr_camera <= 0:
        raise ConfigError("learning rates must be positive")
    return cfg


def config_from_dict(data: dict) -> FitConfig:
    """From a JSON/YAML mapping: {"preset": "fast", "iters": {...}, ...}."""
    data = dict(data)
    return fit_preset(data.pop("preset", DEFAULT_PRESET), **data)

"""The API, the CLI, the worker and the fit agree on the job spec (`diffopt_core.jobspec`): a layer that spells its
own list of presets, exports or foot-lock modes, its own fps cap or its own defaults fails here."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from app.routes.jobs import UPLOAD_BODY
from app.schemas import JobOptions
from conftest import bundle_bytes, service_settings
from diffopt_core import jobspec
from diffopt_core.cli import build_parser
from diffopt_core.errors import ConfigError
from diffopt_core.jobspec import PipelineOptions


def subcommand(name: str) -> argparse.ArgumentParser:
    parser = build_parser(name)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))  # noqa: SLF001 (argparse)
    return sub.choices[name]


def choices_of(parser: argparse.ArgumentParser, dest: str) -> tuple[str, ...]:
    return tuple(next(a for a in parser._actions if a.dest == dest).choices)  # noqa: SLF001 (argparse)


def api_enum(name: str) -> tuple[str, ...]:
    prop = JobOptions.model_json_schema()["properties"][name]
    return tuple(prop["items"]["enum"] if prop.get("type") == "array" else prop["enum"])


def worker_options(raw: dict, tmp_path: Path) -> PipelineOptions:
    from worker.tasks import job_options

    return job_options(raw, service_settings(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite3'}"))


def test_every_layer_lists_the_spec_names() -> None:
    from diffopt_core.fit.config import PRESET_ITERS

    form = UPLOAD_BODY["content"]["multipart/form-data"]["schema"]["properties"]
    for names, api, form_enum, cli in (
            (jobspec.PRESETS, api_enum("preset"), form["preset"]["enum"], choices_of(subcommand("run"), "preset")),
            (jobspec.FOOT_LOCK_MODES, api_enum("foot_lock"), form["foot_lock"]["enum"],
             choices_of(subcommand("run"), "foot_lock")),
            (jobspec.RIGS, api_enum("rig"), form["rig"]["enum"], choices_of(subcommand("run"), "rig")),
            (jobspec.PRIORS, api_enum("prior"), form["prior"]["enum"], choices_of(subcommand("run"), "prior"))):
        assert api == tuple(form_enum) == cli == names
    assert choices_of(subcommand("fit"), "preset") == tuple(PRESET_ITERS) == jobspec.PRESETS
    assert choices_of(subcommand("fit"), "foot_lock") == jobspec.FOOT_LOCK_MODES
    assert choices_of(subcommand("fit"), "prior") == jobspec.PRIORS
    assert api_enum("exports") == jobspec.EXPORTS
    assert choices_of(subcommand("export"), "rig") == jobspec.RIGS


def test_every_layer_caps_the_frame_rate_at_the_spec(tmp_path: Path) -> None:
    from diffopt_core.io import bundle
    from diffopt_core.video import decode

    fps = JobOptions.model_json_schema()["properties"]["fps"]["anyOf"][0]
    form = UPLOAD_BODY["content"]["multipart/form-data"]["schema"]["properties"]["fps"]
    settings = service_settings(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite3'}")
    assert fps["maximum"] == form["maximum"] == settings.max_video_fps == bundle.MAX_FPS == decode.MAX_FPS \
        == jobspec.MAX_FPS
    JobOptions(fps=jobspec.MAX_FPS)
    with pytest.raises(ValidationError):
        JobOptions(fps=jobspec.MAX_FPS + 1)
    with pytest.raises(ConfigError, match="outside"):
        PipelineOptions(fps=jobspec.MAX_FPS + 1).validate()


def test_every_layer_bounds_the_height_at_the_spec(tmp_path: Path) -> None:
    from diffopt_core.errors import BundleError
    from diffopt_core.io.bundle import load_bundle
    from diffopt_core.pipeline_cli import run_options

    lo, hi = jobspec.HEIGHT_RANGE_M
    api = JobOptions.model_json_schema()["properties"]["height_m"]["anyOf"][0]
    form = UPLOAD_BODY["content"]["multipart/form-data"]["schema"]["properties"]["height_m"]
    assert (api["minimum"], api["maximum"]) == (form["minimum"], form["maximum"]) == (lo, hi) == (0.5, 2.5)
    stored = JobOptions(height_m=1.64).model_dump()
    cli = run_options(subcommand("run").parse_args(["v.mp4", "--out", "o", "--height-m", "1.64"]))
    assert worker_options(stored, tmp_path).height_m == cli.height_m == 1.64
    for bad in (lo - 0.01, hi + 0.01):
        with pytest.raises(ValidationError):
            JobOptions(height_m=bad)
        with pytest.raises(ConfigError, match="height"):
            PipelineOptions(height_m=bad).validate()
        with pytest.raises(ConfigError, match="height"):
            worker_options({"height_m": bad}, tmp_path).validate()
    (tmp_path / "tall.npz").write_bytes(bundle_bytes(height_m=np.float64(hi + 0.01)))
    with pytest.raises(BundleError, match="height_m"):
        load_bundle(tmp_path / "tall.npz")


def test_defaults_agree_from_the_api_through_the_worker_and_the_cli(tmp_path: Path) -> None:
    from diffopt_core.pipeline_cli import run_options

    stored = JobOptions().model_dump()  # what the API writes into the job row
    from_worker = worker_options(stored, tmp_path)
    from_cli = run_options(subcommand("run").parse_args(["video.mp4", "--out", "out"]))
    assert from_worker == from_cli == worker_options({}, tmp_path)  # a row without the names: the same defaults
    # every export that needs no external program unless asked otherwise, in every layer; fbx (Blender) on request
    assert from_worker.exports == jobspec.DEFAULT_EXPORTS == tuple(e for e in jobspec.EXPORTS if e != "fbx")
    assert set(jobspec.EXPORT_TOOLS) <= set(jobspec.EXPORTS)
    assert PipelineOptions.from_dict({}) == PipelineOptions()


@pytest.mark.parametrize("preset", jobspec.PRESETS)
def test_each_preset_reaches_the_fit_unchanged(preset: str, tmp_path: Path) -> None:
    from diffopt_core.fit.config import PRESET_ITERS, fit_preset
    from diffopt_core.pipeline_cli import run_options

    options = worker_options(JobOptions(preset=preset, exports=["glb"]).model_dump(), tmp_path)
    cli = run_options(subcommand("run").parse_args(["v.mp4", "--out", "o", "--preset", preset, "--exports", "glb"]))
    assert options.preset == cli.preset == preset
    assert fit_preset(options.preset).iters == PRESET_ITERS[preset]
    assert options.exports == ("npz", "glb") and cli.exports == ("glb",)


def test_a_name_outside_the_spec_is_refused_by_every_layer(tmp_path: Path) -> None:
    with pytest.raises(ValidationError):
        JobOptions(preset="fastest")
    with pytest.raises(SystemExit):
        subcommand("run").parse_args(["v.mp4", "--out", "o", "--preset", "fastest"])
    with pytest.raises(ConfigError, match="unknown preset"):
        PipelineOptions.from_dict({"preset": "fastest"}).validate()
    with pytest.raises(ConfigError, match="unknown job option"):
        worker_options({"preset": "fast", "speed": "max"}, tmp_path)

"""FBX: `diffopt export fbx` and the pipeline's `fbx` export write a binary FBX through headless Blender, and say
which program is missing where Blender is not installed.

The FBX's content (bones, frame range, root path, skinned body) is checked by re-importing it in Blender in
tests/test_export_blender.py (benchmarks/blender_check.py); here: the command line and the pipeline's wiring.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
from test_export_common import real_motion

from diffopt_core.cli import main
from diffopt_core.errors import MissingToolError
from diffopt_core.io.fbx import export_fbx
from diffopt_core.io.motion import save_motion

BLENDER = shutil.which("blender")
FBX_MAGIC = b"Kaydara FBX Binary  \x00"


@pytest.fixture
def motion_npz(tmp_path: Path) -> Path:
    path = tmp_path / "motion.npz"
    save_motion(dataclasses.replace(real_motion(24), fps=23.976), path)
    return path


def test_without_blender_the_command_names_it_and_writes_nothing(motion_npz: Path, monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("PATH", str(motion_npz.parent / "empty"))
    assert main(["export", "fbx", str(motion_npz)]) == 2
    err = capsys.readouterr().err
    assert "diffopt export: error: blender: not found on PATH; the fbx export needs it" in err
    assert "apt-get install -y --no-install-recommends blender python3-numpy" in err
    with pytest.raises(MissingToolError, match="blender"):
        export_fbx(real_motion(24), motion_npz.with_suffix(".fbx"))
    assert sorted(p.name for p in motion_npz.parent.iterdir()) == ["motion.npz"]


def test_glb_and_bvh_need_no_blender(motion_npz: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(motion_npz.parent / "empty"))
    assert main(["export", "glb", str(motion_npz)]) == 0
    assert main(["export", "bvh", str(motion_npz), "--out", str(motion_npz.parent / "m.bvh"), "--units", "m"]) == 0
    assert (motion_npz.parent / "motion.glb").read_bytes()[:4] == b"glTF"
    assert (motion_npz.parent / "m.bvh").read_text().startswith("HIERARCHY")


@pytest.mark.slow
@pytest.mark.skipif(BLENDER is None, reason="blender is not on PATH (apt-get install -y --no-install-recommends "
                                            "blender python3-numpy)")
def test_the_command_and_the_pipeline_write_a_binary_fbx(motion_npz: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from diffopt_core.io.motion import load_motion
    from diffopt_core.jobspec import PipelineOptions
    from diffopt_core.pipeline import RunConfig, _export, export_configs

    assert main(["export", "fbx", str(motion_npz)]) == 0
    fbx = motion_npz.with_suffix(".fbx")
    assert str(fbx) in capsys.readouterr().out
    assert fbx.read_bytes()[:len(FBX_MAGIC)] == FBX_MAGIC
    run = export_configs(RunConfig(options=PipelineOptions(exports=("npz", "fbx")), fit=None))  # type: ignore[arg-type]
    assert run.fbx is not None and run.glb is not None
    (tmp_path / "out").mkdir()
    (art,) = _export("fbx", load_motion(motion_npz), {}, None, tmp_path / "out", motion_npz, run, None)
    assert art.name == "motion.fbx" and art.media_type == "application/octet-stream"
    assert art.path.read_bytes()[:len(FBX_MAGIC)] == FBX_MAGIC
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["motion.fbx"]  # no GLB or temporary left

"""Blender imports the GLB, the BVH and the FBX headless: same frames, bones and root path, keys on integer frames.

Blender is an optional, heavy tool (`apt-get install -y --no-install-recommends blender python3-numpy`, about
2 minutes; scripts/test.sh installs it): these tests run benchmarks/blender_check.py and
scripts/blender_import.py when `blender` is on PATH and are skipped with the reason otherwise. Each Blender start
costs seconds, so each test starts it as few times as it can (one run imports several files).
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
from pathlib import Path

import pytest
from test_export_common import REPO, real_motion

from diffopt_core.io.bvh_writer import export_bvh
from diffopt_core.io.glb import export_glb

BLENDER = shutil.which("blender")
needs_blender = pytest.mark.skipif(
    BLENDER is None, reason="blender is not on PATH (apt-get install -y --no-install-recommends blender "
                            "python3-numpy); benchmarks/blender_check.py records the result in docs/exports.md")
RATES = (23.976, 29.97, 25.0, 30.0)


def blender_check():  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import blender_check as module
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    return module


@pytest.mark.slow
@needs_blender
def test_blender_imports_glb_bvh_and_fbx(tmp_path: Path) -> None:
    check = blender_check()
    result = check.run_check(real_motion(), tmp_path, BLENDER, timeout_s=300)
    frames = result["npz"]["frames"]
    for kind in check.KINDS:
        row = result[kind]
        assert row["frames"] == frames and row["scene_range"] == [1, frames], (kind, row)
        assert row["root_max_error_m"] <= 0.001, (kind, row)  # the pelvis on every frame, within 1 mm
        assert row["path_error_m"] <= check.TOLERANCE_M and row["displacement_error_m"] <= check.TOLERANCE_M
        assert row["upright_all_frames"], (kind, row)
    assert result["glb"]["bones"] == result["fbx"]["bones"] == 23 and result["fbx"]["same_bones_as_glb"]
    assert result["fbx"]["body_skinned"] and result["glb"]["body_skinned"]  # the FBX's mesh follows its armature
    assert result["glb"]["cameras"] == result["fbx"]["cameras"] == ["camera"]
    assert result["passed"], check.table(result)


@pytest.mark.slow
@needs_blender
def test_keys_land_on_integer_frames_at_every_rate(tmp_path: Path) -> None:
    """At 23.976, 29.97, 25 and 30 fps, the GLB, the BVH and the FBX made from that GLB (all in one Blender run):
    every key within 1e-3 of an integer frame, the scene range 1..T and the scene rate the file's."""
    check = blender_check()
    motion = real_motion(48)
    jobs, expected = [], []
    for fps in RATES:
        clip = dataclasses.replace(motion, fps=fps)
        folder = tmp_path / f"{fps:g}"
        folder.mkdir()
        export_glb(clip, folder / "motion.glb")
        export_bvh(clip, folder / "motion.bvh")
        jobs += [{"file": str(folder / "motion.glb"), "fbx": str(folder / "motion.fbx")},
                 {"file": str(folder / "motion.bvh")}, {"file": str(folder / "motion.fbx")}]
        expected += [(fps, kind) for kind in ("glb", "bvh", "fbx")]
    results = check.run_blender_jobs(jobs, BLENDER, timeout_s=300)
    T = motion.root_trans.shape[0]
    for (fps, kind), got in zip(expected, results, strict=True):
        where = (fps, kind, {k: got[k] for k in ("scene_fps", "scene_fps_base", "scene_range", "keys")})
        assert got["keys"] > 0 and got["max_key_offset_frames"] <= 1e-3, where
        assert got["scene_range"] == [1, T], where
        arm = max(got["armatures"], key=lambda a: len(a["bones"]))
        assert arm["action_range"] == [1.0, float(T)], where
        assert abs(got["scene_fps"] / got["scene_fps_base"] - fps) < 1e-3, where
    ntsc = {(fps, kind): got["scene_fps_base"] for (fps, kind), got in zip(expected, results) if fps in (23.976, 29.97)}
    assert all(abs(base - 1.001) < 1e-6 for base in ntsc.values()), ntsc  # Blender's own 23.98 / 29.97 presets


def test_scene_rate_uses_blenders_ntsc_presets() -> None:
    from diffopt_core.io.blender_import import scene_rate

    assert scene_rate(23.976) == scene_rate(24000 / 1001) == (24, 1.001)
    assert scene_rate(29.97) == (30, 1.001) and scene_rate(59.94) == (60, 1.001)
    assert scene_rate(25.0) == (25, 1.0) and scene_rate(30.0) == (30, 1.0)
    fps, base = scene_rate(12.5)
    assert abs(fps / base - 12.5) < 1e-12
    with pytest.raises(ValueError):
        scene_rate(0.0)


def test_retiming_puts_the_glb_importers_keys_on_frames() -> None:
    """Blender 3.4's glTF importer puts key i of a 23.976 fps clip at i / 23.976 x 24 (177.177 for the last of
    178): scaled by 23.976 / 24 and started at 1, every key is on its frame."""
    import numpy as np

    from diffopt_core.io.blender_import import retimed

    times = (np.arange(178) / 23.976).astype(np.float32)  # the GLB's float32 key times
    imported = times.astype(np.float64) * 24
    assert abs(imported[-1] - 177.177) < 1e-3
    np.testing.assert_array_equal(retimed(imported, 23.976 / 24, 0.0, 1), np.arange(1, 179))
    assert retimed(np.array([0.0, 0.5]), 1.0, 0.0, 1)[1] == 1.5  # a key between frames stays there

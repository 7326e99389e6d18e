"""Blender imports the GLB and the BVH headless: same frames, same root distance within 1 cm, upright.

Blender is an optional, heavy tool (`apt-get install -y --no-install-recommends blender`, minutes): this test
runs benchmarks/blender_check.py when `blender` is on PATH and is skipped with the reason otherwise.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest
from test_export_common import REPO, real_motion

BLENDER = shutil.which("blender")


@pytest.mark.slow
@pytest.mark.skipif(BLENDER is None, reason="blender is not on PATH (apt-get install -y --no-install-recommends "
                                            "blender); benchmarks/blender_check.py records the result in "
                                            "docs/exports.md")
def test_blender_imports_glb_and_bvh(tmp_path: Path) -> None:
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        from blender_check import TOLERANCE_M, run_check
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    result = run_check(real_motion(), tmp_path, BLENDER, timeout_s=240)
    for kind in ("glb", "bvh"):
        row = result[kind]
        assert row["frames"] == result["npz"]["frames"], (kind, row)
        assert row["path_error_m"] <= TOLERANCE_M and row["displacement_error_m"] <= TOLERANCE_M, (kind, row)
        assert row["upright_all_frames"], (kind, row)
    assert result["glb"]["cameras"] == ["camera"] and "body" in result["glb"]["meshes"]
    assert result["passed"]

"""FBX export: the motion's GLB converted to a binary FBX by headless Blender.

The one core module that runs Blender. The GLB (`io.glb`) goes in; `blender_import.py` (beside this file, run by
Blender's own Python) imports it at the motion's frame rate with every key on an integer frame and the scene range
set to the clip, then writes the armature, the skinned body, the ground and the camera with the animation baked on
every frame. Axes and units of the FBX: Y up, the character faces +Z, 1 unit = 1 metre (`UnitScaleFactor` 100),
frame 1 = the motion's first frame. Blender is found on PATH (`FbxConfig.blender`); where it is missing the export
raises MissingToolError naming it, before anything is written.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from diffopt_core.errors import MissingToolError, ToolError
from diffopt_core.io.atomic import write_atomic

BLENDER_SCRIPT = Path(__file__).with_name("blender_import.py")
BLENDER_INSTALL = "Debian/Ubuntu: apt-get install -y --no-install-recommends blender python3-numpy"
_MARK = "DIFFOPT_BLENDER_IMPORT "


@dataclass(frozen=True)
class FbxConfig:
    """How Blender is run for the FBX export."""

    blender: str = "blender"
    """Blender executable: a name looked up on PATH, or a path."""
    timeout_s: float = 600.0
    """Longest one conversion may take (Blender's start is a few seconds; a long clip's bake, minutes)."""


def find_blender(blender: str = "blender") -> str:
    """The Blender executable's path, or MissingToolError naming it."""
    found = shutil.which(blender)
    if found is None:
        raise MissingToolError(blender, "the fbx export", BLENDER_INSTALL)
    return found


def blender_command(blender: str, *script_args: str) -> list[str]:
    """A headless, factory-settings Blender running blender_import.py with `script_args` (after `--`)."""
    return [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(BLENDER_SCRIPT), "--",
            *script_args]


def glb_to_fbx(glb: str | Path, fbx: str | Path, config: FbxConfig = FbxConfig()) -> dict[str, Any]:
    """Convert `glb` into a binary FBX at `fbx` (written atomically); returns blender_import.py's summary of the
    imported scene (rate, range, bones)."""
    blender = find_blender(config.blender)
    out: dict[str, Any] = {}

    def convert(tmp: Path) -> None:
        out.update(run_blender(blender, [str(glb), "--fbx", str(tmp)], config.timeout_s))
        if not tmp.exists() or tmp.stat().st_size == 0:
            raise ToolError(config.blender, f"wrote no FBX for {glb}")

    write_atomic(fbx, convert)
    return out


def run_blender(blender: str, script_args: list[str], timeout_s: float) -> dict[str, Any]:
    """Run blender_import.py in Blender; its summary, or ToolError with the end of Blender's output."""
    try:
        proc = subprocess.run(blender_command(blender, *script_args), capture_output=True, text=True,
                              timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        raise ToolError(blender, f"did not finish within {timeout_s:g} s") from None
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith(_MARK)), None)
    if proc.returncode != 0 or line is None:
        tail = (proc.stdout[-1500:] + proc.stderr[-1500:]).strip()
        raise ToolError(blender, f"exit status {proc.returncode}: {tail}")
    return json.loads(line[len(_MARK):])


def export_fbx(motion: Any, path: str | Path, mesh: Any = None, glb_config: Any = None,
               config: FbxConfig = FbxConfig()) -> int:
    """Write `motion` (a `MotionData`) as a binary FBX at `path` through its GLB (`io.glb.export_glb` with `mesh`
    and `glb_config`); returns the FBX's size in bytes."""
    from diffopt_core.io.glb import GlbConfig, export_glb

    find_blender(config.blender)  # before the GLB: a missing Blender fails fast
    with tempfile.TemporaryDirectory(prefix="diffopt-fbx-") as tmp:
        glb = Path(tmp) / "motion.glb"
        export_glb(motion, glb, mesh, GlbConfig() if glb_config is None else glb_config)
        glb_to_fbx(glb, path, config)
    return Path(path).stat().st_size

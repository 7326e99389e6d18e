"""Import a diffopt GLB, BVH or FBX into Blender at its frame rate, keys on integer frames, the scene range = clip.

    blender -b --factory-startup --python-exit-code 1 -P scripts/blender_import.py -- motion.glb --save motion.blend
    blender -P scripts/blender_import.py -- motion.bvh          # opens Blender's window with the motion

Debian 12: `apt-get install -y --no-install-recommends blender python3-numpy` (Blender 3.4.1). The script itself is
diffopt_core/io/blender_import.py (standard library and bpy only; the FBX export runs it too), documented there
and in docs/exports.md; this file runs it from a checkout.
"""

import runpy
from pathlib import Path

runpy.run_path(str(Path(__file__).resolve().parents[1] / "diffopt_core" / "io" / "blender_import.py"),
               run_name="__main__")

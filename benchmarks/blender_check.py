"""Blender import check of the GLB and BVH exports (headless).

    python benchmarks/blender_check.py --npz motion.npz [--out DIR] [--json result.json]

Exports the motion as GLB and BVH (the project's writers), runs `blender -b --factory-startup --python` on this
same file to import each one, and compares what Blender sees with the NPZ: the same number of frames, the
pelvis travelling the same distance (path length and start-to-end displacement) within 1 cm, and the figure
upright on every frame (Blender's +Z up: head above pelvis above both ankles). Exit status 0 when every check
passes, 1 otherwise; the measurements are printed as JSON.

Without --npz it checks the real walk the tests use (Bandai mocap on the canonical body). The result also
gives the file sizes: the GLB's fixed cost (mesh, skin) and its bytes per second of motion, and the BVH's.
`--sizes-only` prints just those, without Blender.
Inside Blender only the standard library and `bpy` are used.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

TOLERANCE_M = 0.01
_MARK = "DIFFOPT_BLENDER_RESULT "


# ---------------------------------------------------------------------------------------------- inside Blender
def _blender_main(glb: str, bvh: str, bvh_scale: float, joints: list[str]) -> dict:
    import bpy  # noqa: PLC0415  (only exists inside Blender)

    def reset() -> None:
        bpy.ops.wm.read_factory_settings(use_empty=True)

    def track(arm: object, start: int, end: int) -> dict[str, list[list[float]]]:
        scene = bpy.context.scene
        out: dict[str, list[list[float]]] = {name: [] for name in joints}
        for f in range(start, end + 1):
            scene.frame_set(f)
            for name in joints:
                p = arm.matrix_world @ arm.pose.bones[name].head
                out[name].append([p.x, p.y, p.z])
        return out

    def frame_range(arm: object) -> tuple[int, int]:
        start, end = arm.animation_data.action.frame_range
        return int(round(start)), int(round(end))

    result: dict = {"blender": bpy.app.version_string}
    reset()
    with open(glb, "rb") as fh:
        head = fh.read(20)
        jlen = int.from_bytes(head[12:16], "little")
        extras = json.loads(fh.read(jlen))["asset"]["extras"]
    fps = float(extras["fps"])
    scene = bpy.context.scene
    scene.render.fps = max(1, int(round(fps)))
    scene.render.fps_base = scene.render.fps / fps  # Blender places glTF keys at time x scene fps
    _patch_numpy_aliases()
    bpy.ops.import_scene.gltf(filepath=glb)
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    start, end = frame_range(arm)
    result["glb"] = {"frames": end - start + 1, "start": start, "positions": track(arm, start, end),
                     "meshes": [o.name for o in bpy.data.objects if o.type == "MESH"],
                     "cameras": [o.name for o in bpy.data.objects if o.type == "CAMERA"]}
    reset()
    _patch_bvh_importer()
    bpy.ops.import_anim.bvh(filepath=bvh, global_scale=bvh_scale, frame_start=1, use_fps_scale=False,
                            update_scene_fps=True, update_scene_duration=True, axis_forward="-Z", axis_up="Y")
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    start, end = frame_range(arm)
    result["bvh"] = {"frames": end - start + 1, "scene_fps": bpy.context.scene.render.fps /
                     bpy.context.scene.render.fps_base, "positions": track(arm, start, end)}
    return result


def _patch_numpy_aliases() -> None:
    """Debian's Blender 3.4.1 glTF add-on uses `np.bool`, removed in NumPy 1.24 (Debian 12 ships 1.24.2)."""
    import numpy as np

    if "bool" not in np.__dict__:
        np.bool = bool


def _patch_bvh_importer() -> None:
    """Debian's Blender 3.4.1 runs on Python 3.11, where the BVH add-on's `open(path, 'rU')` is an error.

    The add-on is fine otherwise; give its module an `open` that drops the obsolete 'U' flag (Blender's own
    builds bundle an older Python and need no patch).
    """
    import builtins

    import io_anim_bvh.import_bvh as importer  # noqa: PLC0415

    def open_without_u(file, mode="r", *args, **kwargs):  # type: ignore[no-untyped-def]
        return builtins.open(file, mode.replace("U", ""), *args, **kwargs)

    importer.open = open_without_u


# ---------------------------------------------------------------------------------------------- outside Blender
def _path_length(points: list[list[float]]) -> float:
    return sum(sum((a - b) ** 2 for a, b in zip(p, q)) ** 0.5 for p, q in zip(points[1:], points[:-1]))


def _displacement(points: list[list[float]]) -> float:
    return sum((a - b) ** 2 for a, b in zip(points[-1], points[0])) ** 0.5


def compare(measured: dict, npz_root: list[list[float]], frames: int) -> dict:
    """The checks, from Blender's measurements and the NPZ's pelvis track (world, +Y up)."""
    checks: dict = {"npz": {"frames": frames, "path_m": _path_length(npz_root),
                            "displacement_m": _displacement(npz_root)}}
    ok = True
    for kind in ("glb", "bvh"):
        pos = measured[kind]["positions"]
        pelvis = pos["pelvis"]
        upright = all(h[2] > p[2] > la[2] and p[2] > ra[2] for h, p, la, ra in
                      zip(pos["head"], pelvis, pos["left_ankle"], pos["right_ankle"]))
        row = {"frames": measured[kind]["frames"], "path_m": _path_length(pelvis),
               "displacement_m": _displacement(pelvis), "upright_all_frames": upright,
               "min_head_above_pelvis_m": min(h[2] - p[2] for h, p in zip(pos["head"], pelvis))}
        row["path_error_m"] = abs(row["path_m"] - checks["npz"]["path_m"])
        row["displacement_error_m"] = abs(row["displacement_m"] - checks["npz"]["displacement_m"])
        row["passed"] = (row["frames"] == frames and row["path_error_m"] <= TOLERANCE_M
                         and row["displacement_error_m"] <= TOLERANCE_M and upright)
        ok = ok and row["passed"]
        checks[kind] = row
    checks["glb"]["meshes"] = measured["glb"]["meshes"]
    checks["glb"]["cameras"] = measured["glb"]["cameras"]
    checks["bvh"]["scene_fps"] = measured["bvh"]["scene_fps"]
    checks["blender"] = measured["blender"]
    checks["passed"] = ok
    return checks


def run_check(motion: object, workdir: Path, blender: str = "blender", timeout_s: float = 300.0) -> dict:
    """Export `motion` to `workdir`, import both files in Blender, return the comparison (see `compare`)."""
    from diffopt_core.io.bvh_writer import UNITS_PER_METRE, BvhConfig, export_bvh
    from diffopt_core.io.glb import export_glb

    workdir.mkdir(parents=True, exist_ok=True)
    glb, bvh = workdir / "motion.glb", workdir / "motion.bvh"
    export_glb(motion, glb)
    config = BvhConfig()
    export_bvh(motion, bvh, config)
    args = {"glb": str(glb), "bvh": str(bvh), "bvh_scale": 1.0 / UNITS_PER_METRE[config.units],
            "joints": ["pelvis", "head", "left_ankle", "right_ankle"]}
    cmd = [blender, "-b", "--factory-startup", "--python", str(Path(__file__).resolve()), "--",
           "--inside-blender", json.dumps(args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith(_MARK)), None)
    if proc.returncode != 0 or line is None:
        raise RuntimeError(f"blender failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    measured = json.loads(line[len(_MARK):])
    root = [[float(v) for v in row] for row in motion.root_trans]
    return compare(measured, root, len(root))


def export_sizes(motion: object) -> dict:
    """GLB and BVH sizes: total, and the marginal bytes per second of motion (from a 2-frame slice)."""
    from diffopt_core.io.bvh_writer import to_bvh_text
    from diffopt_core.io.glb import body_mesh_for, to_glb_bytes

    mesh = body_mesh_for(motion)
    T, fps = len(motion.root_trans), float(motion.fps)
    short = type("Slice", (), {**vars(motion), "local_rotmats": motion.local_rotmats[:2],
                               "root_trans": motion.root_trans[:2], "cam_R": motion.cam_R[:2],
                               "cam_t": motion.cam_t[:2], "cam_intrinsics": motion.cam_intrinsics[:2]})
    out = {"frames": T, "fps": fps, "seconds": T / fps}
    for kind, size_of in (("glb", lambda m: len(to_glb_bytes(m, mesh))), ("bvh", lambda m: len(to_bvh_text(m)))):
        full, two = size_of(motion), size_of(short)
        out[kind] = {"bytes": full, "bytes_per_second": (full - two) / ((T - 2) / fps),
                     "fixed_bytes": two - 2 * (full - two) / (T - 2)}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--npz", type=Path, help="motion.npz to check (default: the tests' real walk)")
    parser.add_argument("--out", type=Path, help="where to write the GLB/BVH (default: a temporary folder)")
    parser.add_argument("--json", type=Path, help="also write the result here")
    parser.add_argument("--blender", default=shutil.which("blender") or "blender")
    parser.add_argument("--sizes-only", action="store_true", help="print the export sizes only (no Blender)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    if args.npz is not None:
        from diffopt_core.io.motion import load_motion

        motion = load_motion(args.npz)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from test_export_common import real_motion

        motion = real_motion()
    if args.sizes_only:
        print(json.dumps(export_sizes(motion), indent=2))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        result = run_check(motion, args.out or Path(tmp), args.blender)
    result["sizes"] = export_sizes(motion)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    if "--inside-blender" in sys.argv:
        payload = json.loads(sys.argv[sys.argv.index("--inside-blender") + 1])
        print(_MARK + json.dumps(_blender_main(**payload)), flush=True)
        sys.stdout.flush()
        os._exit(0)
    sys.exit(main())

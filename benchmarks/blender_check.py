"""Blender import check of the GLB, BVH and FBX exports (headless).

    python benchmarks/blender_check.py [--npz motion.npz] [--out DIR] [--json result.json]

Exports the motion as GLB and BVH (the project's writers) and as FBX (`diffopt_core.io.fbx`: the GLB through
headless Blender), then runs `blender -b --factory-startup --python-exit-code 1 -P` on this same file, which
imports each one with scripts/blender_import.py's `import_motion` (the file's frame rate, keys on integer frames,
the scene range set to the clip) and reads the joints back on every frame. It compares what Blender sees with the
NPZ: the frame count and scene range (1..T), the scene rate, every key within 1e-3 of an integer frame, the bones
(the FBX's the same as the GLB's), the pelvis on every frame within 1 mm of the NPZ's (Blender's Z-up world:
(x, -z, y) of the NPZ's +Y-up one), its path length and start-to-end displacement within 1 cm, and the figure
upright on every frame (head above pelvis above both ankles). Exit status 0 when every check passes, 1 otherwise;
the measurements are printed as JSON, with a short table of bones, frames and root path first.

Without --npz it checks the real walk the tests use (Bandai mocap on the canonical body). The result also
gives the file sizes: the GLB's fixed cost (mesh, skin) and its bytes per second of motion, and the BVH's.
`--sizes-only` prints just those, without Blender.
Inside Blender only the standard library, NumPy and `bpy` are used.
"""

from __future__ import annotations

import argparse
import json
import os
import runpy
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TOLERANCE_M = 0.01
ROOT_TOLERANCE_M = 0.001
KEY_TOLERANCE_FRAMES = 1e-3
KINDS = ("glb", "bvh", "fbx")
JOINTS = ["pelvis", "head", "left_ankle", "right_ankle"]
_MARK = "DIFFOPT_BLENDER_RESULT "


# ---------------------------------------------------------------------------------------------- inside Blender
def _blender_main(jobs: list[dict], joints: list[str]) -> list[dict]:
    """For each job {"file", "fbx"?, "track"?}: an empty scene, `import_motion(file)`, then optionally the scene
    written as FBX (`export_fbx`) and the joints' world positions on every frame of the range."""
    import bpy  # noqa: PLC0415  (only exists inside Blender)

    script = runpy.run_path(str(REPO / "diffopt_core" / "io" / "blender_import.py"))
    results = []
    for job in jobs:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        result = script["import_motion"](job["file"])
        if job.get("fbx"):
            script["export_fbx"](job["fbx"])
        if job.get("track"):
            result["positions"] = _track(joints)
        results.append(result)
    return results


def _track(joints: list[str]) -> dict[str, list[list[float]]]:
    import bpy  # noqa: PLC0415

    scene = bpy.context.scene
    arm = max((o for o in scene.objects if o.type == "ARMATURE"), key=lambda o: len(o.data.bones))
    out: dict[str, list[list[float]]] = {name: [] for name in joints}
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        for name in joints:
            p = arm.matrix_world @ arm.pose.bones[name].head
            out[name].append([p.x, p.y, p.z])
    return out


# ---------------------------------------------------------------------------------------------- outside Blender
def _path_length(points: list[list[float]]) -> float:
    return sum(sum((a - b) ** 2 for a, b in zip(p, q)) ** 0.5 for p, q in zip(points[1:], points[:-1]))


def _displacement(points: list[list[float]]) -> float:
    return sum((a - b) ** 2 for a, b in zip(points[-1], points[0])) ** 0.5


def _blender_world(p: list[float]) -> list[float]:
    """A +Y-up world point (the NPZ's) in Blender's +Z-up world, as the importers convert it."""
    return [p[0], -p[2], p[1]]


def compare(measured: dict[str, dict], npz_root: list[list[float]], fps: float) -> dict:
    """The checks, from Blender's measurements (per kind: `import_motion`'s summary with `positions`) and the
    NPZ's pelvis track (world, +Y up)."""
    frames = len(npz_root)
    truth = [_blender_world(p) for p in npz_root]
    checks: dict = {"npz": {"frames": frames, "fps": fps, "path_m": _path_length(npz_root),
                            "displacement_m": _displacement(npz_root)}}
    ok = True
    for kind, m in measured.items():
        pos = m["positions"]
        pelvis = pos["pelvis"]
        arm = max(m["armatures"], key=lambda a: len(a["bones"]))
        upright = all(h[2] > p[2] > la[2] and p[2] > ra[2] for h, p, la, ra in
                      zip(pos["head"], pelvis, pos["left_ankle"], pos["right_ankle"]))
        first, last = m["scene_range"]
        row = {"frames": last - first + 1, "scene_range": [first, last],
               "scene_fps": m["scene_fps"] / m["scene_fps_base"], "max_key_offset_frames": m["max_key_offset_frames"],
               "bones": len(arm["bones"]), "bone_names": arm["bones"], "armature": arm["name"],
               "path_m": _path_length(pelvis), "displacement_m": _displacement(pelvis),
               "root_max_error_m": max((sum((a - b) ** 2 for a, b in zip(p, q)) ** 0.5 for p, q in zip(pelvis, truth)),
                                       default=float("inf")),
               "upright_all_frames": upright,
               "min_head_above_pelvis_m": min(h[2] - p[2] for h, p in zip(pos["head"], pelvis)),
               "meshes": m["meshes"], "skinned_meshes": m["skinned_meshes"], "cameras": m["cameras"]}
        if kind in ("glb", "fbx"):  # the body mesh follows this armature
            row["body_skinned"] = m["skinned_meshes"].get("body", {}).get("armature") == arm["name"]
        row["path_error_m"] = abs(row["path_m"] - checks["npz"]["path_m"])
        row["displacement_error_m"] = abs(row["displacement_m"] - checks["npz"]["displacement_m"])
        row["passed"] = (row["frames"] == frames == len(pelvis) and row["scene_range"] == [1, frames]
                         and abs(row["scene_fps"] - fps) < 1e-3
                         and row["max_key_offset_frames"] <= KEY_TOLERANCE_FRAMES
                         and row["root_max_error_m"] <= ROOT_TOLERANCE_M
                         and row["path_error_m"] <= TOLERANCE_M and row["displacement_error_m"] <= TOLERANCE_M
                         and upright and row.get("body_skinned", True))
        checks[kind] = row
    if "glb" in checks and "fbx" in checks:
        checks["fbx"]["same_bones_as_glb"] = checks["fbx"]["bone_names"] == checks["glb"]["bone_names"]
        checks["fbx"]["passed"] = checks["fbx"]["passed"] and checks["fbx"]["same_bones_as_glb"]
    ok = all(checks[kind]["passed"] for kind in measured)
    checks["blender"] = next(iter(measured.values()))["blender"]
    checks["passed"] = ok
    return checks


def run_blender_jobs(jobs: list[dict], blender: str = "blender", timeout_s: float = 300.0,
                     joints: list[str] = JOINTS) -> list[dict]:
    """One headless Blender running `_blender_main(jobs, joints)`; its results, in the jobs' order."""
    cmd = [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(Path(__file__).resolve()),
           "--", "--inside-blender", json.dumps({"jobs": jobs, "joints": joints})]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith(_MARK)), None)
    if proc.returncode != 0 or line is None:
        raise RuntimeError(f"blender failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return json.loads(line[len(_MARK):])


def write_exports(motion: object, workdir: Path, blender: str = "blender", fbx: bool = True,
                  rig: str = "canonical") -> dict[str, Path]:
    """motion.glb, motion.bvh (+ .bvh.json) and, with `fbx`, motion.fbx (through Blender) in `workdir`, on the
    rig preset `rig`."""
    from diffopt_core.io.bvh_writer import BvhConfig, export_bvh
    from diffopt_core.io.fbx import FbxConfig, export_fbx
    from diffopt_core.io.glb import GlbConfig, body_mesh_for, export_glb

    workdir.mkdir(parents=True, exist_ok=True)
    paths = {kind: workdir / f"motion.{kind}" for kind in KINDS}
    mesh = body_mesh_for(motion)
    export_glb(motion, paths["glb"], mesh, GlbConfig(rig=rig))
    export_bvh(motion, paths["bvh"], BvhConfig(rig=rig), mesh)
    if fbx:
        export_fbx(motion, paths["fbx"], mesh, GlbConfig(rig=rig), FbxConfig(blender=blender))
    else:
        del paths["fbx"]
    return paths


def run_check(motion: object, workdir: Path, blender: str = "blender", timeout_s: float = 300.0,
              rig: str = "canonical") -> dict:
    """Export `motion` to `workdir` (GLB, BVH, FBX) on the rig preset `rig`, import each in Blender, return the
    comparison (`compare`)."""
    from diffopt_core.io.rigs import rig_preset

    preset = rig_preset(rig)
    paths = write_exports(motion, workdir, blender, rig=rig)
    jobs = [{"file": str(paths[kind]), "track": True} for kind in KINDS]
    tracked = [preset.bone_names[j] for j in JOINTS]
    measured = dict(zip(KINDS, run_blender_jobs(jobs, blender, timeout_s, tracked)))
    for m in measured.values():  # the checks read the joints by their canonical names
        m["positions"] = {j: m["positions"][b] for j, b in zip(JOINTS, tracked)}
    root = [[float(v) for v in row] for row in motion.root_trans]
    result = compare(measured, root, float(motion.fps))
    result["rig"] = rig
    reference = json.loads((REPO / "tests" / "rigs" / f"{rig}.json").read_text())["bones"]
    in_bvh = {n: (None if p == preset.root else p) for n, p in reference.items()
              if n != preset.root and n not in {e[0] for e in preset.end_bones}}  # End Sites are no bones
    for kind in KINDS:
        arm = max(measured[kind]["armatures"], key=lambda a: len(a["bones"]))
        row = result[kind]
        row["top_bone"] = next((b for b, p in zip(arm["bones"], arm["parents"]) if p is None), None)
        row["hierarchy_is_reference"] = dict(zip(arm["bones"], arm["parents"])) == (
            in_bvh if kind == "bvh" else reference)
        row["passed"] = row["passed"] and row["hierarchy_is_reference"]
    result["passed"] = all(result[kind]["passed"] for kind in KINDS)
    result["fbx_bytes"] = paths["fbx"].stat().st_size
    return result


def table(result: dict) -> str:
    """The short table the docs record: per file, bones, frames, scene range and rate, root path and errors."""
    lines = [f"rig: {result.get('rig', 'canonical')}",
             "| file | bones | frames | scene range | scene fps | max key offset | pelvis path | path error | "
             "max root error | passed |", "|---|---|---|---|---|---|---|---|---|---|",
             f"| NPZ | 22 (+ root in GLB/FBX) | {result['npz']['frames']} | | {result['npz']['fps']:g} | | "
             f"{result['npz']['path_m']:.4f} m | | | |"]
    for kind in KINDS:
        r = result.get(kind)
        if r is not None:
            lines.append(f"| {kind.upper()} | {r['bones']} | {r['frames']} | {r['scene_range'][0]}-"
                         f"{r['scene_range'][1]} | {r['scene_fps']:.3f} | {r['max_key_offset_frames']:.1e} | "
                         f"{r['path_m']:.4f} m | {r['path_error_m'] * 1e6:.1f} um | "
                         f"{r['root_max_error_m'] * 1e6:.1f} um | {'yes' if r['passed'] else 'NO'} |")
    names = {kind: result[kind]["bone_names"] for kind in KINDS if kind in result}
    out = "\n".join(lines)
    for kind, bones in names.items():
        r = result[kind]
        out += (f"\n{kind.upper()} bones ({len(bones)}, top {r.get('top_bone')}, hierarchy = tests/rigs/"
                f"{result.get('rig', 'canonical')}.json: {r.get('hierarchy_is_reference')}): {', '.join(bones)}")
    return out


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
    parser.add_argument("--out", type=Path, help="where to write the GLB/BVH/FBX (default: a temporary folder)")
    parser.add_argument("--json", type=Path, help="also write the result here")
    parser.add_argument("--blender", default=shutil.which("blender") or "blender")
    parser.add_argument("--sizes-only", action="store_true", help="print the export sizes only (no Blender)")
    parser.add_argument("--rig", default="canonical",
                        help="rig preset (canonical, mixamo, ue5, unity-humanoid) or 'all' for each in turn")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(REPO))
    if args.npz is not None:
        from diffopt_core.io.motion import load_motion

        motion = load_motion(args.npz)
    else:
        sys.path.insert(0, str(REPO / "tests"))
        from test_export_common import real_motion

        motion = real_motion()
    if args.sizes_only:
        print(json.dumps(export_sizes(motion), indent=2))
        return 0
    from diffopt_core.jobspec import RIGS

    rigs = list(RIGS) if args.rig == "all" else [args.rig]
    results = {}
    for rig in rigs:
        with tempfile.TemporaryDirectory() as tmp:
            out = (args.out / rig if len(rigs) > 1 else args.out) if args.out else Path(tmp)
            results[rig] = run_check(motion, out, args.blender, rig=rig)
        print(table(results[rig]) + "\n", flush=True)
    if rigs == ["canonical"]:
        results["canonical"]["sizes"] = export_sizes(motion)
    result = results[rigs[0]] if len(rigs) == 1 else {"rigs": results,
                                                     "passed": all(r["passed"] for r in results.values())}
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

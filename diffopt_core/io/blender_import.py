"""Import a diffopt GLB, BVH or FBX into Blender at the file's frame rate, with every key on an integer frame.

Runs inside Blender, on its own Python (the standard library and `bpy` only; the core never imports it):

    blender -b --factory-startup --python-exit-code 1 -P scripts/blender_import.py -- motion.glb [--save x.blend]
    blender -P scripts/blender_import.py -- motion.bvh              # the same, then Blender's window opens
    ... -- motion.glb --fbx motion.fbx                               # also write a binary FBX (io/fbx.py)

What it does, in this order:
- Patches two bugs of Debian 12's Blender 3.4.1 add-ons (Blender's own builds have neither; the patches are then
  no-ops): the glTF importer uses `np.bool`, which NumPy 1.24 removed, and the BVH importer opens its file with
  mode 'rU', an error on Python 3.11.
- Sets the scene frame rate to the file's, as Blender stores it: `fps` = the rate rounded, `fps_base` =
  fps / rate (1.001 for 23.976 and 29.97). The rate comes from the GLB's `asset.extras.fps`, from the BVH's
  sidecar `<name>.bvh.json` (else 1 / Frame Time), or from the FBX (its importer sets it).
- Imports, then puts every key on an integer frame. Blender 3.4's glTF and FBX importers place a key at
  time x `render.fps`, the integer part of the rate, ignoring `fps_base` (io_scene_gltf2's
  gltf2_blender_animation_node.py, io_scene_fbx's import_fbx.py), so at 23.976 fps the last of 178 frames
  lands on 177.177. No key time written into a file can fix that while its times stay in seconds, so the
  keys are moved here: scaled by rate / `fps`, shifted so the first frame is `--frame-start` (default 1,
  the BVH and FBX importers' own start), and put on the nearest frame when within 0.01 of it (float32 times).
- Sets the scene range to the imported keys' first and last frame (the BVH importer leaves 1-250 for a short
  clip and adds one frame to a long one; the glTF importer does not touch it).
- GLB: the armature rests in the nodes' rest pose (a rig preset's T-pose; `guess_original_bind_pose` off) and
  its bones get the rig's names from `asset.extras.bone_names` (`mixamorig:Hips`: glTF names cannot hold `:`).
- BVH: scale from the sidecar's `units_per_metre` (else 0.01, centimetres), Forward -Z, Up Y (the writer's axes).
- `--fbx PATH`: a binary FBX of the armature, the skinned meshes and the camera, the animation baked on every
  frame of the scene range, Y up, 1 unit = 1 m (`UnitScaleFactor` 100).

Prints one line `DIFFOPT_BLENDER_IMPORT {json}`: the file, the scene rate and range, each armature's bones and
its action's frame range, the number of keys, and the largest distance of a key from an integer frame.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

MARK = "DIFFOPT_BLENDER_IMPORT "
SNAP_FRAMES = 0.01
"""A key this close to an integer frame (after the rescaling) is put on it: float32 key times drift by
~6e-8 of the time, 1e-3 frames after 10 minutes at 30 fps."""
NTSC = 1.001


def scene_rate(fps: float) -> tuple[int, float]:
    """Blender's (`render.fps`, `render.fps_base`) for a rate: (24, 1.001) for 23.976 and 24000/1001, (25, 1.0)."""
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"frame rate must be positive, got {fps}")
    ntsc = round(fps * NTSC)
    if ntsc >= 1 and abs(ntsc / NTSC - fps) < 5e-4 and abs(fps - round(fps)) > 1e-3:
        return ntsc, NTSC
    whole = max(1, round(fps))
    return whole, whole / fps


def retimed(frames, scale: float, origin: float, start: float):  # type: ignore[no-untyped-def]
    """Imported key frames (a NumPy array) moved to the grid: (frame - origin) * scale + start, each put on the
    nearest integer when within SNAP_FRAMES of it."""
    import numpy as np

    f = (np.asarray(frames, dtype=np.float64) - origin) * scale + start
    near = np.round(f)
    return np.where(np.abs(f - near) <= SNAP_FRAMES, near, f)


def patch_debian_addons() -> None:
    """The two Debian 3.4.1 add-on fixes (see the module docstring); harmless where they are not needed."""
    import builtins

    import numpy as np

    if "bool" not in np.__dict__:
        np.bool = bool  # removed in NumPy 1.24; io_scene_gltf2 3.4 uses it for polygon smoothing flags

    import io_anim_bvh.import_bvh as bvh_importer  # noqa: PLC0415

    def open_without_u(file, mode="r", *args, **kwargs):  # type: ignore[no-untyped-def]
        return builtins.open(file, mode.replace("U", ""), *args, **kwargs)

    bvh_importer.open = open_without_u


def glb_extras(path: Path) -> dict:
    """The GLB's `asset.extras` (the exporter's fps, frames, units ...), {} for another file's."""
    with open(path, "rb") as fh:
        head = fh.read(20)
        if head[:4] != b"glTF":
            return {}
        doc = json.loads(fh.read(int.from_bytes(head[12:16], "little")))
    return dict(doc.get("asset", {}).get("extras") or {})


def bvh_rate_and_scale(path: Path) -> tuple[float, float]:
    """(fps, Blender scale) of a BVH: the sidecar `<name>.bvh.json` when there is one, else 1 / Frame Time and
    centimetres."""
    sidecar = path.with_name(path.name + ".json")
    if sidecar.exists():
        meta = json.loads(sidecar.read_text())
        return float(meta["fps"]), 1.0 / float(meta.get("units_per_metre", 100.0))
    with open(path) as fh:
        for line in fh:
            if line.strip().lower().startswith("frame time:"):
                return 1.0 / float(line.split(":", 1)[1]), 0.01
    raise ValueError(f"{path}: no 'Frame Time:' line")


def _set_rate(scene, fps: float) -> None:  # type: ignore[no-untyped-def]
    scene.render.fps, scene.render.fps_base = scene_rate(fps)


def _new_actions(before: set[str]) -> list:  # type: ignore[type-arg]
    import bpy

    return [a for a in bpy.data.actions if a.name not in before]


def _key_frames(actions: list, prop: str = "co"):  # type: ignore[no-untyped-def, type-arg]
    """Per F-curve, the (n, 2) array of its keys' `prop` (co, handle_left, handle_right)."""
    import numpy as np

    out = []
    for fc in (fc for a in actions for fc in a.fcurves):
        buf = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get(prop, buf)
        out.append((fc, buf.reshape(-1, 2)))
    return out


def _all_frames(actions: list):  # type: ignore[no-untyped-def, type-arg]
    import numpy as np

    curves = _key_frames(actions)
    return np.concatenate([b[:, 0] for _, b in curves]) if curves else np.zeros(0)


def _retime(actions: list, scale: float, start: float) -> tuple[int, int]:  # type: ignore[type-arg]
    """Move every key (and its handles) of `actions` to the grid; returns the first and last frame."""
    frames = _all_frames(actions)
    if frames.size == 0:
        raise ValueError("the file holds no animation")
    origin = float(frames.min())
    for prop in ("co", "handle_left", "handle_right"):
        for fc, buf in _key_frames(actions, prop):
            buf[:, 0] = retimed(buf[:, 0], scale, origin, start)
            fc.keyframe_points.foreach_set(prop, buf.ravel())
    for fc in (fc for a in actions for fc in a.fcurves):
        fc.update()
    frames = _all_frames(actions)
    return int(round(float(frames.min()))), int(round(float(frames.max())))


def _fix_strips(actions: list) -> None:  # type: ignore[type-arg]
    """The importers' NLA strips of the retimed actions span the new frames (they are muted stashes)."""
    import bpy

    names = {a.name for a in actions}
    for obj in bpy.data.objects:
        data = obj.animation_data
        for track in (data.nla_tracks if data else []):
            for strip in track.strips:
                if strip.action is not None and strip.action.name in names:
                    first, last = strip.action.frame_range
                    strip.action_frame_start, strip.action_frame_end = first, last
                    strip.frame_start = first
                    strip.frame_end = first + (last - first) * strip.scale * strip.repeat


def import_motion(path: str | Path, frame_start: int = 1) -> dict:
    """Import a GLB, BVH or FBX into the current scene (see the module docstring); returns the summary."""
    import bpy

    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    scene = bpy.context.scene
    patch_debian_addons()
    before = {a.name for a in bpy.data.actions}
    extras: dict = {}
    if kind in ("glb", "gltf"):
        extras = glb_extras(path) if kind == "glb" else {}
        fps = float(extras.get("fps") or scene.render.fps / scene.render.fps_base)
        scene.render.fps, scene.render.fps_base = scene_rate(fps)[0], 1.0  # the importer: time x render.fps
        # The armature's rest = the nodes' rest pose (a rig preset's T-pose), not the mesh's bind pose (the
        # A-pose its inverse bind matrices encode); Blender re-binds the mesh there. Canonical: the same pose.
        bpy.ops.import_scene.gltf(filepath=str(path), guess_original_bind_pose=False)
        _rename_bones(extras.get("bone_names") or {})
        scale = fps / scene.render.fps
        _set_rate(scene, fps)
    elif kind == "bvh":
        fps, bvh_scale = bvh_rate_and_scale(path)
        _set_rate(scene, fps)
        bpy.ops.import_anim.bvh(filepath=str(path), global_scale=bvh_scale, frame_start=frame_start,
                                use_fps_scale=False, update_scene_fps=False, update_scene_duration=False,
                                axis_forward="-Z", axis_up="Y")
        scale = 1.0  # one key per BVH frame, already on the grid
    elif kind == "fbx":
        bpy.ops.import_scene.fbx(filepath=str(path), anim_offset=float(frame_start))
        fps = scene.render.fps / scene.render.fps_base  # the importer set the file's rate
        scale = _fbx_scale(_new_actions(before), scene.render.fps_base)
    else:
        raise ValueError(f"{path}: not a .glb, .gltf, .bvh or .fbx file")
    actions = _new_actions(before)
    first, last = _retime(actions, scale, frame_start)
    _fix_strips(actions)
    scene.frame_start, scene.frame_end = first, last
    scene.frame_set(first)
    return summary(path, fps, actions, extras)


def _rename_bones(names: dict) -> None:
    """Give the bones the rig's own names (`asset.extras.bone_names`: glTF node name -> bone name, e.g.
    mixamorigHips -> mixamorig:Hips); Blender renames the vertex groups and animation paths with them."""
    import bpy

    for arm in (o for o in bpy.context.scene.objects if o.type == "ARMATURE"):
        for bone in arm.data.bones:
            if names.get(bone.name, bone.name) != bone.name:
                bone.name = names[bone.name]


def _fbx_scale(actions: list, fps_base: float) -> float:  # type: ignore[type-arg]
    """1 / fps_base where the importer placed keys at time x render.fps (Blender 3.4), 1 where it used the true
    rate: whichever puts the keys nearer to integer frames."""
    import numpy as np

    frames = _all_frames(actions)

    def worst(scale: float) -> float:
        f = (frames - frames.min()) * scale
        return float(np.abs(f - np.round(f)).max()) if f.size else 0.0

    return min((1.0 / fps_base, 1.0), key=worst)


def summary(path: Path, fps: float, actions: list, extras: dict) -> dict:  # type: ignore[type-arg]
    """What the import left in the scene (printed after MARK)."""
    import bpy

    scene = bpy.context.scene
    keys = _all_frames(actions)
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    return {
        "file": str(path), "blender": bpy.app.version_string, "fps": fps,
        "scene_fps": scene.render.fps, "scene_fps_base": scene.render.fps_base,
        "scene_range": [scene.frame_start, scene.frame_end],
        "file_frames": extras.get("frames"), "keys": int(keys.size),
        "max_key_offset_frames": float(abs(keys - keys.round()).max()) if keys.size else 0.0,
        "armatures": [{"name": o.name, "bones": [b.name for b in o.data.bones],
                       "parents": [b.parent.name if b.parent else None for b in o.data.bones],
                       "action_range": list(o.animation_data.action.frame_range)
                       if o.animation_data and o.animation_data.action else None} for o in arms],
        "meshes": sorted(o.name for o in scene.objects if o.type == "MESH"),
        "skinned_meshes": {o.name: {"vertices": len(o.data.vertices), "vertex_groups": len(o.vertex_groups),
                                    "armature": mod.object.name if mod.object else None}
                           for o in scene.objects if o.type == "MESH"
                           for mod in o.modifiers if mod.type == "ARMATURE"},
        "cameras": sorted(o.name for o in scene.objects if o.type == "CAMERA"),
    }


def export_fbx(path: str | Path) -> None:
    """The scene as a binary FBX: armature, skinned meshes and camera, every frame of the range baked."""
    import bpy

    bpy.ops.export_scene.fbx(
        filepath=str(path), object_types={"ARMATURE", "MESH", "CAMERA"}, add_leaf_bones=False,
        axis_forward="-Z", axis_up="Y", apply_unit_scale=True, apply_scale_options="FBX_SCALE_UNITS",
        bake_anim=True, bake_anim_use_all_bones=True, bake_anim_use_nla_strips=False,
        bake_anim_use_all_actions=False, bake_anim_force_startend_keying=True, bake_anim_step=1.0,
        bake_anim_simplify_factor=0.0, use_armature_deform_only=False, path_mode="AUTO")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="blender_import.py", description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path, help="motion.glb, motion.bvh (its .bvh.json beside it) or motion.fbx")
    parser.add_argument("--frame-start", type=int, default=1, help="the clip's first frame (default 1)")
    parser.add_argument("--fbx", type=Path, help="also write the scene as a binary FBX here")
    parser.add_argument("--save", type=Path, help="also save the scene as a .blend file here")
    parser.add_argument("--keep-scene", action="store_true",
                        help="import into the current scene (default: remove its objects first)")
    args = parser.parse_args(argv)
    import bpy

    if not args.keep_scene:
        for obj in list(bpy.data.objects):  # the start-up cube, light and camera
            bpy.data.objects.remove(obj)
    result = import_motion(args.file, args.frame_start)
    if args.fbx is not None:
        export_fbx(args.fbx)
        result["fbx"] = str(args.fbx)
    if args.save is not None:
        bpy.ops.wm.save_as_mainfile(filepath=str(args.save))
    print(MARK + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    status = main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
    if status:
        sys.exit(status)

"""`diffopt export FORMAT MOTION.npz [--out PATH]`: a fitted motion.npz as GLB, BVH or FBX (the FBX through Blender).

The same writers as the pipeline's exports (docs/exports.md); the file goes beside the motion unless `--out` says
otherwise. A missing Blender is an error naming it, before anything is written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from diffopt_core.jobspec import DEFAULT_RIG, RIGS

FORMATS = ("glb", "bvh", "fbx")


def _export(args: argparse.Namespace) -> int:
    from diffopt_core.body.model import body_for
    from diffopt_core.cli import body_dir_from_env
    from diffopt_core.io.bvh_writer import BvhConfig, export_bvh
    from diffopt_core.io.fbx import FbxConfig, export_fbx, find_blender
    from diffopt_core.io.glb import GlbConfig, body_mesh_for, export_glb
    from diffopt_core.io.motion import load_motion

    if args.format == "fbx":
        find_blender(args.blender)  # before loading anything
    motion = load_motion(args.motion)
    out = args.out or Path(args.motion).with_suffix(f".{args.format}")
    mesh = body_mesh_for(motion, body_for(str(motion.body_model) or None, body_dir_from_env()))
    if args.format == "bvh":
        size = export_bvh(motion, out, BvhConfig(units=args.units, rig=args.rig, tpose_frame=args.tpose_frame), mesh)
    else:
        glb = GlbConfig(rig=args.rig)
        size = export_glb(motion, out, mesh, glb) if args.format == "glb" else \
            export_fbx(motion, out, mesh, glb, FbxConfig(blender=args.blender))
    print(f"{out}\t{size} bytes")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `export` subcommand."""
    e = subparsers.add_parser("export", help="motion.npz -> GLB, BVH or FBX",
                              description="Write a fitted motion.npz as GLB, BVH (+ .bvh.json) or binary FBX (the "
                                          "GLB converted by headless Blender, which must be on PATH).")
    e.add_argument("format", choices=FORMATS, help="file format")
    e.add_argument("motion", type=Path, help="motion.npz (docs/motion.md)")
    e.add_argument("--out", type=Path, help="output file (default: the motion's name with the format's suffix)")
    e.add_argument("--units", choices=("cm", "m"), default="cm", help="BVH length unit (default cm)")
    e.add_argument("--rig", default=DEFAULT_RIG, choices=RIGS,
                   help=f"skeleton: bone names, hierarchy and rest pose (default {DEFAULT_RIG}; docs/exports.md)")
    e.add_argument("--tpose-frame", action="store_true",
                   help="BVH: frame 0 is the rig's rest pose (all angles 0), the motion starts at frame 1")
    e.add_argument("--blender", default="blender", help="Blender executable for fbx (default: blender on PATH)")
    e.set_defaults(func=_export)

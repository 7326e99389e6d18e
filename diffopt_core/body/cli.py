"""`diffopt body import-smpl MODEL --name NAME` (build a body asset from your own SMPL file) and `diffopt body list`."""

from __future__ import annotations

import argparse
from pathlib import Path


def _import_smpl(args: argparse.Namespace) -> int:
    from diffopt_core.body.model import DEFAULT_BODY_DIR, load_body
    from diffopt_core.body.smpl import import_smpl
    from diffopt_core.cli import body_dir_from_env

    out = args.out or (body_dir_from_env() or DEFAULT_BODY_DIR) / f"{args.name}.npz"
    arrays = import_smpl(args.model, out, args.name, args.components,
                         tuple(args.face_vertices) if args.face_vertices else None)
    body = load_body(str(Path(out).resolve()))
    print(f"wrote {out}: body {body.name!r}, {body.num_vertices} vertices, {body.num_shape} shape components, "
          f"height {body.height():.3f} m, rest pose {body.rest_pose}; {arrays['source']}")
    print(f"licence: {body.licence}")
    print(f"use it with `diffopt fit BUNDLE --out DIR --body {args.name}` or `diffopt run INPUT --out DIR "
          f"--body {args.name}`" + ("" if args.out is None else " (with DIFFOPT_BODY_DIR set to its folder)"))
    return 0


def _list(args: argparse.Namespace) -> int:
    from diffopt_core.body.model import BODY_MODEL_NAME, DEFAULT_BODY_DIR, load_body
    from diffopt_core.cli import body_dir_from_env
    from diffopt_core.errors import DiffoptError

    print(f"{BODY_MODEL_NAME}\t(shipped)")
    for path in sorted((body_dir_from_env() or DEFAULT_BODY_DIR).glob("*.npz")):
        try:
            body = load_body(str(path))
            print(f"{body.name}\t{path}\t{body.rest_pose}, {body.num_shape} shape components")
        except DiffoptError as exc:
            print(f"(unreadable)\t{path}\t{exc}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("body", help="body models: import your own SMPL, list installed ones")
    sub = parser.add_subparsers(dest="body_command", metavar="ACTION", required=True)
    i = sub.add_parser("import-smpl", help="convert an SMPL / SMPL+H / SMPL-X model file (.pkl or .npz)")
    i.add_argument("model", type=Path, help="e.g. SMPL_NEUTRAL.pkl from smpl.is.tue.mpg.de (not redistributable)")
    i.add_argument("--name", required=True, help="name jobs use to ask for it, e.g. smpl-neutral")
    i.add_argument("--out", type=Path, default=None, help="asset path (default $DIFFOPT_BODY_DIR/NAME.npz)")
    i.add_argument("--components", type=int, default=10, help="shape components (betas) to keep")
    i.add_argument("--face-vertices", type=int, nargs=5, metavar="ID",
                   help="nose, eye, eye, ear, ear vertex ids (needed for meshes other than SMPL's and SMPL-X's)")
    i.set_defaults(func=_import_smpl)
    ls = sub.add_parser("list", help="the shipped body and those installed in $DIFFOPT_BODY_DIR")
    ls.set_defaults(func=_list)

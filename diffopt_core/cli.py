"""The `diffopt` command line. Subcommands are registered as entry points in the `diffopt.commands` group.

Each entry point names a function `register(subparsers) -> None` that adds one or more subparsers and sets
`func=callable(args) -> int` on them. Keeping registration in metadata lets `app/` and `worker/` add commands
(`serve`, `keys`) while the core never imports them.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib.metadata import entry_points
from pathlib import Path

from diffopt_core import __version__
from diffopt_core.errors import DiffoptError


def body_dir_from_env() -> Path | None:
    """The command line's folder of installed body assets: $DIFFOPT_BODY_DIR (None: the core's default). The one
    environment variable the commands read; the core takes the folder as an argument."""
    value = os.environ.get("DIFFOPT_BODY_DIR")
    return Path(value) if value else None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """All subcommands, or only `command`'s when it names one (its module may import torch: ~10 s on 2 cores)."""
    parser = argparse.ArgumentParser(prog="diffopt", description="Global human motion from a moving camera.")
    parser.add_argument("--version", action="version", version=f"diffopt {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    eps = sorted(entry_points(group="diffopt.commands"), key=lambda e: e.name)
    chosen = [ep for ep in eps if ep.name == command]
    for ep in chosen or eps:
        ep.load()(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(next((a for a in argv if not a.startswith("-")), None))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except DiffoptError as exc:
        print(f"diffopt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"diffopt {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

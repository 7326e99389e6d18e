"""The `diffopt` command line. Subcommands are registered as entry points in the `diffopt.commands` group.

Each entry point names a function `register(subparsers) -> None` that adds one or more subparsers and sets
`func=callable(args) -> int` on them. Keeping registration in metadata lets `app/` and `worker/` add commands
(`serve`, `keys`) while the core never imports them.
"""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import AbstractContextManager, nullcontext
from importlib.metadata import entry_points
from pathlib import Path

from diffopt_core import __version__
from diffopt_core.errors import DiffoptError


def body_dir_from_env() -> Path | None:
    """The command line's folder of installed body assets: $DIFFOPT_BODY_DIR (None: the core's default). The one
    environment variable the commands read; the core takes the folder as an argument."""
    value = os.environ.get("DIFFOPT_BODY_DIR")
    return Path(value) if value else None


class ProgressBar:
    """One console line for a long command: the stage (and its step), percent done, elapsed time and ETA. The ETA
    is tqdm's at the average rate since the start (`smoothing=0`), the same estimate as the service's `eta_s`
    (`pipeline.eta_seconds`)."""

    FORMAT = "{desc:<22} {percentage:3.0f}%|{bar:20}| {elapsed} elapsed, ETA {remaining}"

    def __init__(self, disable: bool = False) -> None:
        from tqdm import tqdm

        self._bar = tqdm(total=1000, desc="starting", bar_format=self.FORMAT, file=sys.stderr, smoothing=0,
                         disable=disable)

    def update(self, stage: str, fraction: float, step: int = 0, total: int = 0) -> None:
        """Show `stage` (with `step`/`total` when total > 0) at `fraction` (0..1) of the whole command."""
        self._bar.set_description_str(f"{stage} {step}/{total}" if total else stage, refresh=False)
        self._bar.update(max(0, min(1000, round(1000 * fraction)) - self._bar.n))

    def write(self, message: str) -> None:
        """A line above the bar (warnings), without breaking it."""
        self._bar.write(message, file=sys.stderr)

    def close(self) -> None:
        self._bar.close()


def console(verbose: bool) -> AbstractContextManager[None]:
    """Where a command runs: the third party's log noise (TFLite, absl, protobuf) silenced unless `verbose`."""
    if verbose:
        return nullcontext()
    from diffopt_core.runtime import quiet_console

    return quiet_console()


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

"""The core's exception tree. Every user-facing failure is a `DiffoptError` with a one-line message."""

from __future__ import annotations


class DiffoptError(Exception):
    """Base class: a problem with the user's input or configuration, never an internal bug."""

    code = "diffopt_error"


class BundleError(DiffoptError):
    """A track bundle is missing data or holds invalid data. `problems` lists every issue found."""

    code = "invalid_bundle"

    def __init__(self, problems: list[str], source: str = "bundle") -> None:
        self.problems = list(problems)
        self.source = source
        super().__init__(f"{source}: " + "; ".join(self.problems))


class FormatError(DiffoptError):
    """A file (BVH, ASF/AMC, motion NPZ, checkpoint) could not be parsed. `line` is 1-based where known."""

    code = "invalid_file"

    def __init__(self, message: str, path: str | None = None, line: int | None = None) -> None:
        self.path, self.line = path, line
        where = "" if path is None else (f"{path}:{line}: " if line is not None else f"{path}: ")
        super().__init__(where + message)


class ConfigError(DiffoptError):
    """A configuration value is out of range or unknown."""

    code = "invalid_config"


class VideoError(DiffoptError):
    """A video cannot be opened, decoded, or is outside the configured limits."""

    code = "invalid_video"


class CancelledError(DiffoptError):
    """The caller's cancel flag was set; the fit stopped at a step boundary."""

    code = "cancelled"


class ToolError(DiffoptError):
    """An external program the core runs for an export (Blender for FBX) failed. `tool` names it."""

    code = "tool_failed"

    def __init__(self, tool: str, message: str) -> None:
        self.tool = tool
        super().__init__(f"{tool}: {message}")


class MissingToolError(ToolError):
    """An export needs a program that is not installed. `tool` names it, `install` says how to get it."""

    code = "tool_missing"

    def __init__(self, tool: str, needed_for: str, install: str) -> None:
        self.needed_for, self.install = needed_for, install
        super().__init__(tool, f"not found on PATH; {needed_for} needs it ({install})")

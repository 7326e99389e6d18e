"""The fixed clip set of the accuracy benchmark: clips the shipped prior never saw in training.

Every clip here is in the prior checkpoint's `held_out` list (the prior's by-name split, `prior/dataset.py`);
`python benchmarks/accuracy_clips.py` checks that against the installed checkpoint and prints the list.
Paths are relative to the shared mocap folder (`$DIFFOPT_SHARED_DATA/mocap`, default `../shared/data/mocap`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

TRIMMED_CLIPS: tuple[str, ...] = (
    "bandai/dataset-2/dataset-2_walk_exhausted_003.bvh.gz",  # walk, 315 frames at 30 fps
    "bandai/dataset-2/dataset-2_walk-turn-right_masculine_007.bvh.gz",  # walk with a turn, 210
    "bandai/dataset-2/dataset-2_run_exhausted_018.bvh.gz",  # run, 135
)
"""Trimmed protocol: each clip's most dynamic 100 frames."""
UNTRIMMED_CLIPS: tuple[str, ...] = (
    "bandai/dataset-2/dataset-2_walk_exhausted_003.bvh.gz",
)
"""Untrimmed protocol: whole clips from frame 0."""
EXTRA_CLIPS: tuple[str, ...] = (
    "cmu/acrnn_dance/salsa/14.bvh",  # salsa, 975 frames
    "cmu/asfamc/01/01_09.amc.gz",  # playground: climb, hang, swing, drop, 1060 frames
)
"""Held-out long clips used for the input measurements; the next to benchmark when CPU time allows."""
INPUT_CLIPS = TRIMMED_CLIPS + EXTRA_CLIPS
"""Clips of the input-quality table (`accuracy_inputs.py`)."""


def mocap_root() -> Path:
    """The shared mocap folder."""
    base = os.environ.get("DIFFOPT_SHARED_DATA")
    data = Path(base) if base else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    return data / "mocap"


def paths(names: tuple[str, ...]) -> list[str]:
    """Absolute paths of clip names."""
    return [str(mocap_root() / n) for n in names]


def main() -> int:
    from diffopt_core.prior import load_default_prior

    prior = load_default_prior()
    held = set(prior.model.held_out) if prior is not None else None
    bad = [n for n in INPUT_CLIPS + UNTRIMMED_CLIPS if held is not None and n not in held]
    for n in dict.fromkeys(INPUT_CLIPS + UNTRIMMED_CLIPS):
        print(n, "held out" if held is not None and n in held else "NOT HELD OUT" if held else "(no prior)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

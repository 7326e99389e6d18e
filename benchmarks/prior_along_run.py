"""The model card's "along the run" table: held-out loss and sample statistics at each kept snapshot of one
prior training run.

    diffopt prior train ... --out runs/prior30k --snapshot-every 5000
    for s in 5000 10000 ...; do diffopt prior eval --data runs/mocap20.npz --checkpoint runs/prior30k/prior_step$s.pt \
        --parts val samples --out runs/prior30k/eval_step$s.json; done      # and eval_val_samples.json for the end
    python benchmarks/prior_along_run.py runs/prior30k

Reads RUN/history.json (the held-out x0-MSE of the EMA weights every `eval_every` steps) and RUN/eval_step*.json
plus RUN/eval_val_samples.json (the final checkpoint); prints one row per evaluated checkpoint, with the held-out
real windows' statistics last.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

SAMPLE_KEYS = ("foot_skate_speed_m_s", "foot_skate_ratio", "bone_length_cv", "joint_speed_p90_m_s")


def main(run: Path) -> None:
    history = json.loads((run / "history.json").read_text())
    val_at = {h["step"]: h for h in history["history"]}
    evals = {int(m.group(1)): p for p in run.glob("eval_step*.json") if (m := re.match(r"eval_step(\d+)", p.stem))}
    final = run / "eval_val_samples.json"
    if final.is_file():
        evals[int(history["meta"]["steps"])] = final
    print("| step | minutes | held-out x0-MSE (mean over t) | t = 900 | " + " | ".join(SAMPLE_KEYS) + " |")
    print("|---:|---:|---:|---:|" + "---:|" * len(SAMPLE_KEYS))
    real = None
    for step in sorted(evals):
        r = json.loads(evals[step].read_text())
        h = val_at.get(step)
        loss = f"{h['val_mean']:.4f} | {h['val']['900']:.4f}" if h else "n/a | n/a"
        minutes = f"{h['minutes']:.1f}" if h else "n/a"
        s = r["samples"]["samples"]
        real = r["samples"]["held_out_real"]
        print(f"| {step:,} | {minutes} | {loss} | " + " | ".join(f"{s[k]:.3f}" for k in SAMPLE_KEYS) + " |")
    if real is not None:
        print("| held-out real | | | | " + " | ".join(f"{real[k]:.3f}" for k in SAMPLE_KEYS) + " |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))

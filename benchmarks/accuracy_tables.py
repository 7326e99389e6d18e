"""Print the Markdown tables of a benchmark JSON written by `diffopt bench --json`.

    python benchmarks/accuracy_tables.py runs/bench/trimmed.json
    python benchmarks/accuracy_tables.py --merge a.json b.json   # one table from runs split over processes
    python benchmarks/accuracy_tables.py --seeds 0 --merge a.json b.json   # only the seeds every clip has (a
                                                                           # run stopped part-way, seed-major)
"""

from __future__ import annotations

import sys

from diffopt_core.eval.tables import load_result, per_clip_table, seed_table, summary_table


def _merged(paths: list[str]):
    """One result from files of the same configuration (e.g. the clips split over two processes)."""
    results = [load_result(p) for p in paths]
    first, meta = results[0]
    for other, _ in results[1:]:
        if other.config != first.config:
            raise SystemExit(f"cannot merge: configurations differ ({first.config} vs {other.config})")
        first.records.extend(other.records)
    meta = {**meta, "command": " + ".join(m.get("command", "") for _, m in results),
            "wall_s": sum(m.get("wall_s", 0.0) for _, m in results),
            "complete": all(m.get("complete") for _, m in results)}
    return [(" + ".join(paths), first, meta)]


def _only_seeds(result, seeds: tuple[int, ...]):
    import dataclasses

    result.records = [r for r in result.records if r.seed in seeds]
    result.config = dataclasses.replace(result.config, seeds=seeds)
    return result


def main(argv: list[str]) -> int:
    seeds = None
    if argv[:1] == ["--seeds"]:
        n = next((i for i, a in enumerate(argv[1:], 1) if not a.isdigit()), len(argv))
        seeds, argv = tuple(int(a) for a in argv[1:n]), argv[n:]
    if argv[:1] == ["--merge"]:
        items = _merged(argv[1:])
    else:
        items = [(path, *load_result(path)) for path in argv]
    if seeds is not None:
        items = [(path, _only_seeds(result, seeds), meta) for path, result, meta in items]
    for path, result, meta in items:
        print(f"<!-- {path}: {meta.get('command')} | {meta.get('machine')} | wall {meta.get('wall_s', 0):.0f} s"
              f" | prior {meta.get('prior')} | complete {meta.get('complete')} -->\n")
        print(per_clip_table(result))
        print()
        print(summary_table(result))
        print()
        if len(result.config.seeds) > 1:
            print(seed_table(result))
            print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

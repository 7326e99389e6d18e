"""The benchmark runner on a tiny real run: every method runs, numbers repeat from the same seed, the JSON has
the documented keys, and clips the prior was trained on are refused."""

from __future__ import annotations

import json
import math

import pytest

from diffopt_core.errors import ConfigError
from diffopt_core.eval.bench import METHODS, BenchConfig, run_benchmark
from diffopt_core.eval.cli import check_clips
from diffopt_core.eval.clips import load_mocap_clip
from diffopt_core.eval.tables import per_clip_table, summary_table

WALK = "mocap/bandai/dataset-2/dataset-2_walk_exhausted_003.bvh.gz"
TINY = BenchConfig(seeds=(0,), protocol="trimmed", max_frames=24, iters=(3, 2, 2), with_vertices=False)


@pytest.fixture(scope="module")
def walk(shared_data):
    return load_mocap_clip(shared_data / WALK)


@pytest.fixture(scope="module")
def tiny_result(walk):
    return run_benchmark([walk], TINY, prior=None)


@pytest.mark.slow
def test_every_method_runs_and_scores(tiny_result):
    table = tiny_result.table()
    assert set(table) == {"bandai/dataset-2/dataset-2_walk_exhausted_003.bvh.gz", "mean"}
    assert [r.error for r in tiny_result.records] == [None] * len(METHODS)
    for method in METHODS:
        for fam in ("local", "glamr", "emdb2", "plausibility"):
            for key, value in table["mean"][method][fam].items():
                assert math.isfinite(value) or key in ("rte_pct", "foot_sliding"), (method, fam, key)
    assert "| init |" in per_clip_table(tiny_result) and "ΔG-MPJPE" in summary_table(tiny_result)
    # the optimisers move away from the init
    assert table["mean"]["diffopt"]["local"]["mpjpe"] != table["mean"]["init"]["local"]["mpjpe"]


@pytest.mark.slow
def test_same_seed_reproduces_the_numbers(walk, tiny_result):
    again = run_benchmark([walk], BenchConfig(**{**TINY.__dict__, "methods": ("init", "diffopt", "no-warmup")}),
                          prior=None)
    a, b = tiny_result.table()["mean"], again.table()["mean"]
    for m in ("init", "diffopt", "no-warmup"):
        assert a[m] == b[m]


@pytest.mark.slow
def test_cli_json_keys(shared_data, tmp_path, capsys):
    from diffopt_core.cli import main

    out = tmp_path / "bench.json"
    rc = main(["bench", "--clips", str(shared_data / WALK), "--methods", "init", "diffopt", "--max-frames", "20",
               "--iters", "2", "1", "1", "--no-vertices", "--allow-seen-clips", "--json", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert isinstance(doc["mean"]["diffopt"]["glamr"]["g_mpjpe"], float)
    assert isinstance(doc["mean"]["init"]["emdb2"]["w_mpjpe100"], float)
    assert doc["_meta"]["config"]["methods"] == ["init", "diffopt"] and len(doc["_runs"]) == 2
    assert "MPJPE / G-MPJPE" in capsys.readouterr().out


def test_held_out_check():
    assert check_clips(["a"], None, False)[0].startswith("no trained prior")
    assert check_clips(["a"], ["a", "b"], False) == []
    with pytest.raises(ConfigError, match="training set"):
        check_clips(["a", "c"], ["a"], False)
    assert check_clips(["c"], ["a"], True) == ["clip seen by the prior in training: c"]
    assert check_clips(["bandai/x", "cmu/held"], ["cmu/held"], False, ["cmu"]) == []  # a CMU-only prior
    with pytest.raises(ConfigError, match="cmu/seen"):
        check_clips(["bandai/x", "cmu/seen"], ["cmu/held"], False, ["cmu"])


def test_bad_config_is_refused():
    with pytest.raises(ConfigError, match="unknown method"):
        BenchConfig(methods=("init", "magic")).check()
    with pytest.raises(ConfigError, match="protocol"):
        BenchConfig(protocol="half").check()
    with pytest.raises(ConfigError, match="unknown option 'anchor_follow'"):
        BenchConfig(fit_overrides={"anchor_follow": True}).check()
    from diffopt_core.eval.cli import _overrides

    with pytest.raises(ConfigError, match="--overrides is not JSON"):
        _overrides("{camera_reg: 10}")
    with pytest.raises(ConfigError, match="JSON object"):
        _overrides("[1]")


def test_fit_overrides_change_the_optimising_methods_and_leave_the_starts_alone():
    from diffopt_core.eval.bench import fit_config_for

    cfg = BenchConfig(fit_overrides={"weights": {"camera_reg": 10.0}})
    assert fit_config_for("diffopt", cfg, 0).weights.camera_reg == 10.0
    assert fit_config_for("no-mdm", cfg, 0).weights.camera_reg == 10.0
    assert fit_config_for("no-mdm", cfg, 0).use_prior is False
    assert fit_config_for("init", cfg, 0) == fit_config_for("init", BenchConfig(), 0)


def test_seed_table_pairs_runs_by_segment_and_seed():
    from diffopt_core.eval.bench import BenchConfig, BenchResult, RunRecord
    from diffopt_core.eval.tables import seed_table

    def rec(seg, seed, method, g):
        m = {"local": {"mpjpe": 50.0}, "glamr": {"g_mpjpe": g}, "emdb2": {"w_mpjpe100": 1.0, "rte_pct": 2.0,
                                                                      "foot_sliding": 3.0}}
        return RunRecord(clip=seg, segment=seg, seed=seed, method=method, metrics=m, seconds=1.0)

    g = {("a", 0): (100, 90), ("a", 1): (200, 230), ("b", 0): (300, 280), ("b", 1): (400, 390)}  # diffopt, no-mdm
    records = [r for (seg, seed), (d, n) in g.items() for r in (rec(seg, seed, "diffopt", d),
                                                                 rec(seg, seed, "no-mdm", n))]
    table = seed_table(BenchResult(BenchConfig(seeds=(0, 1), methods=("diffopt", "no-mdm")), records))
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines()[2:]}
    # per-seed clip means: diffopt 200 / 300 -> 250 ± 70.7; no-mdm 185 / 310 -> 247.5 ± 88.4
    assert "| 250.0 ± 70.7 |" in rows["diffopt"] and "| 247.5 ± 88.4 |" in rows["no-mdm"]
    # paired deltas -10, +30, -20, -10 -> mean -2.5, sd 22.2; better on 3 of 4
    assert rows["no-mdm"].endswith("| -2.5 ± 22.2 | 3 of 4 |")

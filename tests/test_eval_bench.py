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


def test_same_seed_reproduces_the_numbers(walk, tiny_result):
    again = run_benchmark([walk], BenchConfig(**{**TINY.__dict__, "methods": ("init", "diffopt", "no-warmup")}),
                          prior=None)
    a, b = tiny_result.table()["mean"], again.table()["mean"]
    for m in ("init", "diffopt", "no-warmup"):
        assert a[m] == b[m]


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


def test_bad_config_is_refused():
    with pytest.raises(ConfigError, match="unknown method"):
        BenchConfig(methods=("init", "magic")).check()
    with pytest.raises(ConfigError, match="protocol"):
        BenchConfig(protocol="half").check()

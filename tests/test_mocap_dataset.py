"""The 20 fps training archive: keys, licences, duplicates, short and broken clips, CLI."""

from __future__ import annotations

import argparse
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO_ROOT as REPO, SHARED_DATA as DATA
from diffopt_core.errors import ConfigError
from diffopt_core.io.bvh import read_text
from diffopt_core.mocap.cli import register
from diffopt_core.mocap.dataset import LICENCES, build_dataset
from diffopt_core.mocap.stats import archive_stats, format_stats

MOCAP = DATA / "mocap"

WALK = "bandai/dataset-2/dataset-2_walk_normal_001.bvh.gz"  # 273 frames at 30 fps
LOOP = "bandai/dataset-1/dataset-1_walk_normal_002.bvh.gz"  # 31 frames: shorter than 2 s
AMC = "cmu/asfamc/02/02_01.amc.gz"  # 343 frames at 120 fps
ICLONE_DUP = "cmu/iclone_bvh/002_01.bvh"  # the same CMU take (subject 2, trial 1) on another rig


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    r = tmp_path_factory.mktemp("mocap")
    for rel in (WALK, LOOP, AMC, ICLONE_DUP, "cmu/asfamc/02/02.asf", "cmu/cmu_trials.csv"):
        (r / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(MOCAP / rel, r / rel)
    lines = read_text(MOCAP / WALK).splitlines()
    (r / "bandai/dataset-2/broken.bvh").write_text("\n".join(lines[:-5]) + "\n")
    return r


def test_build_writes_the_archive(root: Path, tmp_path: Path):
    s = build_dataset(root, tmp_path / "m.npz")
    d = np.load(tmp_path / "m.npz")
    assert set(d.files) >= {"joints", "clip_offsets", "clip_names", "clip_groups", "clip_licences", "fps"}
    assert list(d["clip_names"]) == [WALK, AMC]  # sorted by path
    assert list(d["clip_groups"]) == ["bandai", "cmu"]
    assert list(d["clip_licences"]) == [LICENCES["bandai"], LICENCES["cmu"]]
    assert "CC BY-NC 4.0" in LICENCES["bandai"] and "may not be resold" in LICENCES["cmu"]
    n_amc, n_walk = int(np.floor(342 * 20 / 120 + 1e-9)) + 1, int(np.floor(272 * 20 / 30.0000300 + 1e-9)) + 1
    assert list(np.diff(d["clip_offsets"])) == [n_walk, n_amc] and d["clip_offsets"][0] == 0
    assert d["joints"].dtype == np.float32 and d["joints"].shape == (n_amc + n_walk, 22, 3)
    assert float(d["fps"]) == 20.0
    assert s.clips == 2 and s.frames == n_amc + n_walk
    assert s.skipped_short == (LOOP,)
    assert [b[0] for b in s.broken] == ["bandai/dataset-2/broken.bvh"] and "truncated motion" in s.broken[0][1]
    assert s.duplicates == ((ICLONE_DUP, AMC),)
    rows = {r["skeleton"]: r for r in archive_stats(tmp_path / "m.npz")}
    assert rows["bandai"]["clips"] == 1 and 0.35 < rows["cmu_asf"]["femur"] < 0.5
    assert "| bandai | 1 |" in format_stats(list(rows.values()))
    walk = d["joints"][:n_walk]
    speed = np.linalg.norm(walk[-1, 0, [0, 2]] - walk[0, 0, [0, 2]]) / ((len(walk) - 1) / 20.0)
    assert 1.0 < speed < 1.8


def test_groups_and_two_workers(root: Path, tmp_path: Path):
    one = build_dataset(root, tmp_path / "a.npz", groups=("cmu",))
    two = build_dataset(root, tmp_path / "b.npz", groups=("cmu",), workers=2)
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert one.per_group == two.per_group == {"cmu": (1, one.frames)}
    assert np.array_equal(a["joints"], b["joints"]) and list(a["clip_groups"]) == ["cmu"]
    with pytest.raises(ConfigError, match="workers must be 1 or 2"):
        build_dataset(root, tmp_path / "c.npz", workers=3)
    with pytest.raises(ConfigError, match="unknown group 'amass'"):
        build_dataset(root, tmp_path / "c.npz", groups=("amass",))


def test_cli_build(root: Path, tmp_path: Path, capsys):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["mocap", "build", "--data", str(root), "--out", str(tmp_path / "c.npz"),
                              "--groups", "bandai"])
    assert args.func(args) == 0
    out = capsys.readouterr()
    assert "1 clips" in out.out and "skipped 1 short, 1 broken" in out.out and "broken.bvh" in out.err
    entry = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["entry-points"]["diffopt.commands"]
    assert entry["mocap"] == "diffopt_core.mocap.cli:register"


def test_canonical_proportions_archive(root: Path, tmp_path: Path):
    from diffopt_core.body.model import load_body

    rest = load_body().rest_joints(None).detach().cpu().numpy()
    build_dataset(root, tmp_path / "p.npz", groups=("cmu",), proportions="canonical")
    d = np.load(tmp_path / "p.npz")
    femur = np.linalg.norm(d["joints"][:, 4] - d["joints"][:, 1], axis=1)
    assert str(d["proportions"]) == "canonical"
    assert np.allclose(femur, np.linalg.norm(rest[4] - rest[1]), atol=1e-5)
    with pytest.raises(ConfigError, match="proportions must be"):
        build_dataset(root, tmp_path / "q.npz", proportions="smpl")

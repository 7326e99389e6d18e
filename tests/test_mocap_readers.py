"""BVH and ASF/AMC readers on the real files in ../shared/data/mocap, and on malformed copies of them."""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

import numpy as np
import pytest

from conftest import SHARED_DATA as DATA
from diffopt_core.errors import FormatError
from diffopt_core.geometry.arrays import euler_deg_to_rotmat
from diffopt_core.io import asfamc, bvh

MOCAP = DATA / "mocap"
CMU_UNIT = 0.0254 / 0.45


def _all_motion_files() -> list[Path]:
    suffixes = (".bvh", ".bvh.gz", ".amc", ".amc.gz")
    return sorted(p for p in MOCAP.rglob("*") if p.name.endswith(suffixes))


def _sample(n_per_group: int = 8) -> list[Path]:
    """A deterministic spread: n evenly spaced files (sorted by path) of each folder group, so every group and
    both formats appear. Parsing all 2,252 files takes about a minute on 2 shared cores, over the test budget;
    `diffopt mocap build` parses every one of them (it reports broken files)."""
    groups: dict[str, list[Path]] = {}
    for p in _all_motion_files():
        rel = p.relative_to(MOCAP).parts
        groups.setdefault("/".join(rel[:2]), []).append(p)
    out = []
    for files in groups.values():
        idx = np.unique(np.linspace(0, len(files) - 1, min(n_per_group, len(files))).round().astype(int))
        out += [files[i] for i in idx]
    return out


def _trial_frames() -> dict[str, int]:
    with (MOCAP / "cmu" / "cmu_trials.csv").open(newline="") as fh:
        return {row["file"]: int(row["frames"]) for row in csv.DictReader(fh)}


def _load_any(path: Path) -> tuple[int, float]:
    if ".amc" in path.name:
        skel = asfamc.load_asf(_asf_for(path))
        m = asfamc.load_amc(path, skel)
        return m.num_frames, 120.0
    m = bvh.load_bvh(path)
    return m.num_frames, m.fps


def _asf_for(amc: Path) -> Path:
    return amc.with_name(amc.name.split("_")[0] + ".asf")


def test_sample_covers_every_group():
    groups = {"/".join(p.relative_to(MOCAP).parts[:2]) for p in _sample()}
    assert groups == {"bandai/dataset-1", "bandai/dataset-2", "cmu/acrnn_dance", "cmu/asfamc", "cmu/fixtures",
                      "cmu/iclone_bvh"}
    assert len(_all_motion_files()) == 174 + 1940 + 28 + 43 + 61 + 6


@pytest.mark.parametrize("path", _sample(), ids=lambda p: p.relative_to(MOCAP).as_posix())
def test_file_parses_with_header_frame_count(path: Path):
    frames, fps = _load_any(path)
    assert frames > 0 and (abs(fps - 30.0) < 0.01 or abs(fps - 120.0) < 0.1)
    rel = path.relative_to(MOCAP / "cmu").as_posix().removesuffix(".gz") if "cmu" in path.parts else None
    if rel is not None:
        assert frames == _trial_frames()[rel]


def test_bandai_per_joint_channel_counts():
    m = bvh.load_bvh(MOCAP / "bandai/dataset-2/dataset-2_walk_normal_001.bvh.gz")
    assert m.names[:2] == ("joint_Root", "Hips")
    assert m.channels[0] == ("Zrotation", "Xrotation", "Yrotation")
    assert m.channels[1][:3] == ("Xposition", "Yposition", "Zposition")
    assert sum(len(c) for c in m.channels) == 69
    loop = bvh.load_bvh(MOCAP / "bandai/dataset-1/dataset-1_walk_normal_002.bvh.gz")
    assert sum(len(c) for c in loop.channels) == 72 and loop.has_position[0] and loop.has_position[1]


def test_bvh_fk_follows_channel_order():
    """Two joints, ZXY on the root and YXZ on the child: FK must equal the hand-built product."""
    text = ("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            "Yrotation\n JOINT b\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Yrotation Xrotation Zrotation\n  End Site\n"
            "  {\n   OFFSET 5 0 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.5\n1 2 3 30 40 50 10 20 70\n")
    m = bvh.parse_bvh(text)
    P = bvh.forward_kinematics(m, scale=1.0)
    r = lambda ax, d: euler_deg_to_rotmat(np.array([d]), ax)  # noqa: E731
    Ra = r("Z", 30) @ r("X", 40) @ r("Y", 50)
    Rb = r("Y", 10) @ r("X", 20) @ r("Z", 70)
    assert np.allclose(P[0, 0], [1, 2, 3])
    assert np.allclose(P[0, 1], np.array([1, 2, 3]) + Ra @ [0, 10, 0])
    assert np.allclose(P[0, 2], P[0, 1] + Ra @ Rb @ [5, 0, 0])
    assert m.names == ("a", "b", "b_End") and m.fps == 2.0


def test_iclone_root_offset_needs_add_convention():
    m = bvh.load_bvh(MOCAP / "cmu/iclone_bvh/002_04.bvh")
    toes = [m.index("CC_Base_L_ToeBase"), m.index("CC_Base_R_ToeBase")]
    add = bvh.forward_kinematics(m, 0.01, "add")[:, toes, 1].min()
    replace = bvh.forward_kinematics(m, 0.01, "replace")[:, toes, 1].min()
    assert -0.05 < add < 0.1 and replace < -0.9


def test_gzip_and_plain_read_the_same(tmp_path: Path):
    src = MOCAP / "cmu/fixtures/bvh11/131_03.bvh"  # CRLF header, LF motion lines
    gz = tmp_path / "x.bvh.gz"
    gz.write_bytes(gzip.compress(src.read_bytes()))
    a, b = bvh.load_bvh(src), bvh.load_bvh(gz)
    assert np.array_equal(a.local_rotations, b.local_rotations) and a.num_frames == 1102


def test_cmu_asf_fk_is_plausible():
    skel = asfamc.load_asf(MOCAP / "cmu/asfamc/02/02.asf")
    walk = asfamc.load_amc(MOCAP / "cmu/asfamc/02/02_01.amc.gz", skel)  # "walk"
    P = asfamc.forward_kinematics(skel, walk)
    n = skel.names.index
    femur = np.linalg.norm(P[:, n("lfemur")] - P[:, n("lhipjoint")], axis=1)
    assert np.allclose(femur, femur[0]) and 0.35 < femur[0] < 0.5
    assert 0.8 < np.median(P[:, 0, 1]) < 1.1
    speed = np.linalg.norm(P[-1, 0, [0, 2]] - P[0, 0, [0, 2]]) / ((walk.num_frames - 1) / 120.0)
    assert 1.0 < speed < 1.8
    toes = P[:, [n("ltoes"), n("rtoes")], 1].min(axis=1)
    assert -0.03 < np.percentile(toes, 5) < 0.06
    assert np.median(P[:, n("head"), 1] - toes) > 1.2  # Y is up


def test_amc_and_bvh_of_the_same_take_agree_on_the_legs():
    """fairmotion's 01_01.bvh is a conversion of asfamc 01_01: the foot trajectories must match."""
    skel = asfamc.load_asf(MOCAP / "cmu/asfamc/01/01.asf")
    amc = asfamc.forward_kinematics(skel, asfamc.load_amc(MOCAP / "cmu/asfamc/01/01_01.amc.gz", skel))
    m = bvh.load_bvh(MOCAP / "cmu/fixtures/fairmotion/01_01.bvh")
    P = bvh.forward_kinematics(m, CMU_UNIT, "add")
    n = min(len(amc), len(P))
    err = np.linalg.norm(P[:n, m.index("LeftToeBase")] - amc[:n, skel.names.index("lfoot")], axis=1)
    assert np.median(err) < 0.01


def _corrupt(tmp_path: Path, src: Path, edit) -> Path:
    lines = bvh.read_text(src).splitlines()
    out = tmp_path / src.name.removesuffix(".gz")
    out.write_text("\n".join(edit(lines)) + "\n")
    return out


def _motion_start(lines: list[str]) -> int:
    return next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time")) + 1


BANDAI = MOCAP / "bandai/dataset-1/dataset-1_bow_active_001.bvh.gz"


def test_bvh_truncated_motion_names_line(tmp_path: Path):
    path = _corrupt(tmp_path, BANDAI, lambda ls: ls[:-10])
    with pytest.raises(FormatError, match=r"truncated motion: header says 128 frames, found 118") as e:
        bvh.load_bvh(path)
    assert e.value.line == len(bvh.read_text(BANDAI).splitlines()) - 10 + 1 and f"{path}:" in str(e.value)


def test_bvh_bad_value_count_names_line(tmp_path: Path):
    def edit(ls):
        k = _motion_start(ls) + 4
        ls[k] = " ".join(ls[k].split()[:-1])
        return ls
    with pytest.raises(FormatError, match=r"expected 69 values \(sum of CHANNELS\), found 68") as e:
        bvh.load_bvh(_corrupt(tmp_path, BANDAI, edit))
    assert e.value.line == _motion_start(bvh.read_text(BANDAI).splitlines()) + 5


def test_bvh_non_numeric_value_names_line(tmp_path: Path):
    def edit(ls):
        k = _motion_start(ls) + 7
        w = ls[k].split()
        w[10] = "1.2.3"
        ls[k] = " ".join(w)
        return ls
    with pytest.raises(FormatError, match=r"non-numeric value '1.2.3'") as e:
        bvh.load_bvh(_corrupt(tmp_path, BANDAI, edit))
    assert e.value.line == _motion_start(bvh.read_text(BANDAI).splitlines()) + 8


def test_bvh_bad_channels_header_names_line(tmp_path: Path):
    path = _corrupt(tmp_path, BANDAI, lambda ls: [ln.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                                                             "CHANNELS 4 Zrotation Xrotation Yrotation", 1)
                                                  for ln in ls])
    with pytest.raises(FormatError, match=r"unknown channel 'JOINT'") as e:
        bvh.load_bvh(path)
    assert e.value.line == 6


def test_amc_malformed_names_line(tmp_path: Path):
    skel = asfamc.load_asf(MOCAP / "cmu/asfamc/02/02.asf")
    lines = bvh.read_text(MOCAP / "cmu/asfamc/02/02_03.amc.gz").splitlines()
    bad = list(lines)
    k = next(i for i, ln in enumerate(bad) if ln.startswith("lfemur"))
    bad[k] = "lfemur 1 2 x"
    (tmp_path / "a.amc").write_text("\n".join(bad))
    with pytest.raises(FormatError, match=r"non-numeric value 'x' for bone 'lfemur'") as e:
        asfamc.load_amc(tmp_path / "a.amc", skel)
    assert e.value.line == k + 1
    bad[k] = "lfemur 1 2"
    (tmp_path / "b.amc").write_text("\n".join(bad))
    with pytest.raises(FormatError, match=r"bone 'lfemur' needs 3 values \(ASF dof\), found 2") as e:
        asfamc.load_amc(tmp_path / "b.amc", skel)
    assert e.value.line == k + 1
    (tmp_path / "c.amc").write_text("\n".join(lines[:-3]))
    with pytest.raises(FormatError, match=r"truncated: last frame 173 lacks bones"):
        asfamc.load_amc(tmp_path / "c.amc", skel)

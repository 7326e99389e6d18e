"""BVH export: written, read back by the project's reader, same joint positions within 1 mm."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_export_common import real_motion

from diffopt_core.body.canonical import JOINT_NAMES
from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.geometry.rotations import axis_angle_to_rotmat, euler_to_rotmat
from diffopt_core.io.bvh import forward_kinematics, load_bvh
from diffopt_core.io.bvh_writer import BvhConfig, export_bvh, to_bvh_text


@pytest.mark.parametrize("units, scale", [("cm", 0.01), ("m", 1.0)])
def test_round_trip_through_the_project_reader(tmp_path: Path, units: str, scale: float) -> None:
    m = real_motion()
    path = tmp_path / "motion.bvh"
    export_bvh(m, path, BvhConfig(units=units))
    bvh = load_bvh(path)
    assert bvh.num_frames == m.num_frames and abs(bvh.fps - m.fps) < 1e-4
    assert bvh.names[0] == "pelvis" and bvh.channels[0][:3] == ("Xposition", "Yposition", "Zposition")
    assert all(c[-3:] == ("Zrotation", "Xrotation", "Yrotation") for c in bvh.channels if c)
    idx = [bvh.index(n) for n in JOINT_NAMES]
    for mode in ("replace", "add"):  # the ROOT OFFSET is 0, so both readings agree
        joints = forward_kinematics(bvh, scale=scale, translation=mode)[:, idx]
        err = np.abs(joints - m.joints_world).max()
        assert err < 1e-3, f"{units}/{mode}: {err * 1000:.3f} mm"
    meta = json.loads((tmp_path / "motion.bvh.json").read_text())
    assert (meta["units"], meta["up_axis"], meta["frames"]) == (units, "Y", m.num_frames)


def test_gimbal_lock_and_wrapping_angles_survive(tmp_path: Path) -> None:
    """X = +-90 deg (ZXY's singularity) and a root spinning past 180 deg round-trip exactly."""
    m = real_motion()
    T = m.num_frames
    spin = torch.zeros(T, 3, dtype=torch.float64)
    spin[:, 1] = torch.linspace(0, 4 * np.pi, T)
    lock = torch.stack([torch.linspace(-1, 1, T), torch.full((T,), np.pi / 2), torch.full((T,), 0.3)], -1)
    R = m.local_rotmats.copy()
    R[:, 0] = axis_angle_to_rotmat(spin).numpy()
    R[:, 4] = euler_to_rotmat(lock.double(), "ZXY").numpy()
    from diffopt_core.body.model import forward_kinematics as fk

    joints, _ = fk(torch.as_tensor(R), torch.as_tensor(m.root_trans), torch.as_tensor(m.rest_joints))
    spun = type("M", (), {**vars(m), "local_rotmats": R})
    export_bvh(spun, tmp_path / "spin.bvh", BvhConfig(sidecar=False))
    assert not (tmp_path / "spin.bvh.json").exists()
    bvh = load_bvh(tmp_path / "spin.bvh")
    got = forward_kinematics(bvh, scale=0.01)[:, [bvh.index(n) for n in JOINT_NAMES]]
    assert np.abs(got - joints.numpy()).max() < 1e-3
    root_y = np.array([float(line.split()[5]) for line in (tmp_path / "spin.bvh").read_text().splitlines()[-T:]])
    assert np.abs(np.diff(root_y)).max() < 10.0, "Euler angles are unwrapped: no 360 deg jumps between frames"


def test_bad_input_and_config() -> None:
    m = real_motion()
    with pytest.raises(ConfigError, match="units"):
        to_bvh_text(m, BvhConfig(units="inch"))
    nan = m.root_trans.copy()
    nan[3, 1] = np.nan
    with pytest.raises(FormatError, match="root_trans holds NaN"):
        to_bvh_text(type("M", (), {**vars(m), "root_trans": nan}))
    scaled = m.local_rotmats.copy()
    scaled[2, 5] *= 1.1
    with pytest.raises(FormatError, match="local_rotmats: 1 matrices are not rotations"):
        to_bvh_text(type("M", (), {**vars(m), "local_rotmats": scaled}))
    with pytest.raises(FormatError, match="rest_joints must have shape"):
        to_bvh_text(type("M", (), {**vars(m), "rest_joints": m.rest_joints[:21]}))

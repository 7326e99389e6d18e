"""The foot plant (`fit.foot_plant`): planted spans, their pins, and the leg solve that holds a stance foot still on
a real held-out mocap walk whose pelvis was made to wobble."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from diffopt_core.body.canonical import FOOT_JOINTS
from diffopt_core.body.model import load_body
from diffopt_core.eval.clips import load_mocap_clip
from diffopt_core.eval.ground_truth import build_ground_truth
from diffopt_core.fit.foot_plant import PlantConfig, pin_targets, plant_feet, planted_mask, spans
from diffopt_core.prior.dataset import is_held_out

WALK = "bandai/dataset-2/dataset-2_walk_exhausted_015.bvh.gz"
FPS = 30.0
HEIGHT = np.array([0.08, 0.02, 0.08, 0.02])


def test_spans_are_half_open_runs():
    assert spans(np.array([0, 1, 1, 0, 1], dtype=bool)) == [(1, 3), (4, 5)]
    assert spans(np.zeros(3, dtype=bool)) == []


def test_a_pin_is_the_spans_median_on_the_floor():
    feet = np.zeros((6, 4, 3))
    feet[:, 0, 0] = [0.0, 0.01, 0.02, 0.03, 0.5, 0.6]
    feet[:, 0, 1] = 0.1
    mask = np.zeros((6, 4), dtype=bool)
    mask[:4, 0] = True
    pins = pin_targets(feet, HEIGHT, mask)
    assert np.allclose(pins[:4, 0], [0.015, 0.08, 0.0])
    assert np.isnan(pins[4:, 0]).all() and np.isnan(pins[:, 1:]).all()


def test_only_low_feet_are_planted_and_short_spans_are_left_free():
    T = 10
    feet = np.zeros((T, 4, 3))
    feet[..., 1] = HEIGHT + 0.3  # every point high in the air...
    feet[:, 1, 1] = HEIGHT[1] + 0.01  # ...but the left toe, low and still
    feet[:6, 3, 1] = HEIGHT[3] + 0.01  # the right toe low but sliding at 1.5 m/s
    feet[:, 3, 0] = np.arange(T) * 0.05
    contacts = np.zeros((T, 4))
    contacts[:, 0] = 1.0  # the odometer's contact on a foot 30 cm up is not believed
    contacts[2:4, 2] = 1.0
    feet[2:4, 2, 1] = HEIGHT[2]  # a 2-frame contact on the floor: too short
    mask = planted_mask(feet, HEIGHT, FPS, contacts, PlantConfig())
    assert mask[:, 1].all()
    assert not mask[:, 0].any() and not mask[:, 2].any() and not mask[:, 3].any()


@pytest.fixture(scope="module")
def wobbly_walk(shared_data):
    """The walk's truth with a 3 cm, 1.4 Hz sideways sway added to the pelvis: every planted foot then slides."""
    assert is_held_out(WALK, 0.05)
    truth = build_ground_truth(load_mocap_clip(shared_data / "mocap" / WALK), FPS, start=0, num_frames=120)
    t = np.arange(truth.num_frames) / FPS
    sway = np.stack((0.03 * np.sin(2 * np.pi * 1.4 * t), 0 * t, 0.03 * np.cos(2 * np.pi * 1.4 * t)), -1)
    return truth, truth.root_trans + sway


def test_the_plant_holds_a_sliding_stance_foot_still(wobbly_walk):
    truth, wobbly = wobbly_walk
    body = load_body()
    R = torch.as_tensor(truth.local_rotmats)
    rest = torch.as_tensor(truth.rest_joints)
    foot = list(FOOT_JOINTS)
    true_feet = truth.joints_world[:, foot]
    true_speed = np.linalg.norm(np.diff(true_feet[..., [0, 2]], axis=0), axis=-1) * FPS
    stance = np.zeros(true_feet.shape[:2], dtype=bool)
    stance[1:] = true_speed < 0.15  # where the real foot stands
    contacts = stance.astype(float)

    out = plant_feet(R, torch.as_tensor(wobbly), rest, FPS, contacts, body.forward_kinematics, None)
    with torch.no_grad():
        before, _ = body.forward_kinematics(R, torch.as_tensor(wobbly), rest)
        after, _ = body.forward_kinematics(out.local_rotmats, out.root_trans, rest)
    mask = planted_mask(before[:, foot].numpy(), truth.rest_joints[foot, 1], FPS, contacts, PlantConfig())
    assert mask.mean() > 0.3

    def slide(j: torch.Tensor) -> float:
        step = np.linalg.norm(np.diff(j[:, foot].numpy()[..., [0, 2]], axis=0), axis=-1) * FPS
        both = mask[1:] & mask[:-1]
        both &= np.concatenate((np.zeros((1, 4), dtype=bool), mask[1:-1] & mask[:-2]))  # not the first step in
        return float(step[both].mean())

    assert slide(before) > 0.12  # the sway: about 0.26 m/s at the pelvis, most of it at a planted foot
    assert slide(after) < 0.25 * slide(before)
    assert out.report["pin_error_after_mm"] < 0.3 * out.report["pin_error_before_mm"]
    shift = (out.root_trans - torch.as_tensor(wobbly)).norm(dim=-1)
    assert float(shift.max()) < 0.03  # the legs did the work; the path is the fit's
    swing = ~mask.any(1)
    moved = np.linalg.norm((after - before).numpy()[:, 0], axis=-1)
    assert float(moved[swing].mean() if swing.any() else 0.0) < 0.02

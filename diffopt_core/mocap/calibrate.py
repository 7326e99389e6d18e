"""Measure the derived-joint constants of `joint_maps` on the canonical body's rest pose.

`python -m diffopt_core.mocap.calibrate` prints them; tests/test_mocap_retarget.py checks that the constants in
joint_maps.py still match the shipped body asset.
"""

from __future__ import annotations

import numpy as np

from diffopt_core.body.canonical import JOINT_INDEX as J


def measure_constants(rest: np.ndarray) -> dict[str, object]:
    """(22, 3) rest joints (metres, feet on y = 0) -> the fractions and weights used by the retargeting."""
    mid = 0.5 * (rest[J["left_hip"]] + rest[J["right_hip"]])
    axis = rest[J["neck"]] - mid
    pelvis_fraction = float(np.dot(rest[J["pelvis"]] - mid, axis) / np.dot(axis, axis))
    chain = rest[[J["pelvis"], J["spine1"], J["spine2"], J["spine3"], J["neck"]]]
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(chain, axis=0), axis=1))))
    spine_fractions = tuple(float(a) for a in arc[1:4] / arc[-1])
    basis = np.stack((rest[J["spine3"]], rest[J["neck"]], rest[J["left_shoulder"]]), axis=1)  # (3, 3) columns
    # Least squares with the weights constrained to sum to 1 (an affine combination, so it is translation-free).
    A = np.vstack((basis, 10.0 * np.ones((1, 3))))
    b = np.concatenate((rest[J["left_collar"]], [10.0]))
    weights = tuple(float(w) for w in np.linalg.lstsq(A, b, rcond=None)[0])
    foot_height = float(0.5 * (rest[J["left_foot"], 1] + rest[J["right_foot"], 1]))
    return {"PELVIS_FRACTION": pelvis_fraction, "SPINE_FRACTIONS": spine_fractions,
            "COLLAR_WEIGHTS": weights, "FOOT_REST_HEIGHT": foot_height}


def main() -> None:
    from diffopt_core.body.model import load_body

    rest = load_body().rest_joints(None).detach().cpu().numpy().astype(np.float64)
    for key, value in measure_constants(rest).items():
        print(f"{key} = {np.round(value, 4).tolist()}")
    bone = lambda a, b: float(np.linalg.norm(rest[J[a]] - rest[J[b]]))  # noqa: E731
    print(f"# rest body: femur {bone('left_knee', 'left_hip'):.3f} m, shin {bone('left_ankle', 'left_knee'):.3f} m, "
          f"hip width {bone('left_hip', 'right_hip'):.3f} m, pelvis to neck {bone('neck', 'pelvis'):.3f} m")


if __name__ == "__main__":
    main()

"""Build `assets/canonical_body.npz` from the Anny body model (run once; the result is committed).

    python -m diffopt_core.body.build_asset [--samples 400] [--components 10] [--seed 0]

Anny (Apache-2.0 code, CC0 MakeHuman assets) is Z-up and faces -Y; the canonical frame is +Y up, facing +Z, left
+X, so points map as (x, y, z) -> (x, z, -y). The asset holds a linear shape space (PCA over random Anny
phenotypes) of rest vertices, the 22 canonical joints and five face points for COCO keypoints, the mesh faces,
and Anny's skinning weights summed onto the canonical joints (top 4 per vertex). At run time the project never
imports Anny: building the model's cache takes minutes on a fresh machine, reading this file takes milliseconds.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from diffopt_core.body.canonical import JOINT_NAMES

ASSET_PATH = Path(__file__).with_name("assets") / "canonical_body.npz"
ADULT_AGE = (0.6, 1.0)

# Canonical joint -> Anny bone whose head is the joint centre.
JOINT_FROM_BONE_HEAD: dict[str, str] = {
    "pelvis": "root", "left_hip": "upperleg01.L", "right_hip": "upperleg01.R",
    "spine1": "spine03", "left_knee": "lowerleg01.L", "right_knee": "lowerleg01.R", "spine2": "spine02",
    "left_ankle": "foot.L", "right_ankle": "foot.R", "spine3": "spine01", "left_foot": "toe3-1.L",
    "right_foot": "toe3-1.R", "neck": "neck01", "left_collar": "clavicle.L", "right_collar": "clavicle.R",
    "head": "head", "left_shoulder": "upperarm01.L", "right_shoulder": "upperarm01.R",
    "left_elbow": "lowerarm01.L", "right_elbow": "lowerarm01.R", "left_wrist": "wrist.L", "right_wrist": "wrist.R",
}


def _segment_of_bone(label: str) -> str:
    """The canonical joint whose rotation moves this Anny bone (the bone lies between that joint and its child)."""
    side = "left_" if label.endswith(".L") else "right_" if label.endswith(".R") else ""
    base = label.split(".")[0]
    if base in ("root", "pelvis", "spine05", "spine04"):
        return "pelvis"
    table = {"spine03": "spine1", "spine02": "spine2", "spine01": "spine3", "head": "head", "eye": "head"}
    if base in table:
        return table[base]
    if base.startswith("neck"):
        return "neck"
    prefixes = (("upperleg", "hip"), ("lowerleg", "knee"), ("foot", "ankle"), ("toe", "foot"),
                ("clavicle", "collar"), ("shoulder", "collar"), ("upperarm", "shoulder"),
                ("lowerarm", "elbow"), ("wrist", "wrist"), ("finger", "wrist"), ("metacarpal", "wrist"))
    for prefix, joint in prefixes:
        if base.startswith(prefix):
            return side + joint
    raise ValueError(f"unmapped Anny bone {label!r}")


def _to_canonical(p: np.ndarray) -> np.ndarray:
    return np.stack((p[..., 0], p[..., 2], -p[..., 1]), axis=-1)


def _face_points(verts: np.ndarray, bone_heads: dict[str, np.ndarray]) -> np.ndarray:
    """Nose tip and ears as mesh vertices, eyes from Anny's eye bones: (5, 3) in COCO order, canonical frame."""
    head = bone_heads["head"]
    near = np.linalg.norm(verts - head, axis=1) < 0.16
    idx = np.nonzero(near & (verts[:, 1] > head[1]))[0]
    nose = idx[np.argmax(verts[idx, 2])]
    left_ear = idx[np.argmax(verts[idx, 0])]
    right_ear = idx[np.argmin(verts[idx, 0])]
    return np.stack((verts[nose], bone_heads["eye.L"], bone_heads["eye.R"], verts[left_ear], verts[right_ear]))


def build(samples: int, components: int, seed: int) -> dict[str, np.ndarray]:
    import anny  # imported here only: the run-time body never needs it

    model = anny.Anny()
    labels = list(model.bone_labels)
    gen = torch.Generator().manual_seed(seed)
    phen = torch.rand((samples, len(model.phenotype_labels)), generator=gen, dtype=torch.float64)
    age = model.phenotype_labels.index("age")
    # Anny's age anchors are newborn -1/3, baby 0, child 1/3, young 2/3, old 1: keep teenagers to the elderly.
    phen[:, age] = ADULT_AGE[0] + (ADULT_AGE[1] - ADULT_AGE[0]) * phen[:, age]
    phen[0] = 0.5
    phen[0, age] = 0.75
    points = []
    for i in range(samples):
        kwargs = {k: phen[i : i + 1, j] for j, k in enumerate(model.phenotype_labels)}
        coeffs = model.get_phenotype_blendshape_coefficients(**kwargs)
        out = model.get_rest_model(coeffs)
        verts = _to_canonical(out["rest_vertices"][0].double().numpy())
        heads = _to_canonical(out["rest_bone_heads"][0].double().numpy())
        by_name = {label: heads[k] for k, label in enumerate(labels)}
        joints = np.stack([by_name[JOINT_FROM_BONE_HEAD[n]] for n in JOINT_NAMES])
        face = _face_points(verts, by_name)
        allp = np.concatenate((verts, joints, face))
        allp[:, 1] -= verts[:, 1].min()  # feet on y = 0
        allp[:, [0, 2]] -= joints[0, [0, 2]]  # pelvis above the origin
        points.append(allp.reshape(-1))
    X = np.stack(points)
    mean = X.mean(0)
    _, S, Vt = np.linalg.svd(X - mean, full_matrices=False)
    std = S[:components] / np.sqrt(samples - 1)
    basis = (Vt[:components] * std[:, None]).reshape(components, -1, 3)  # coefficient 1 = one std

    V = model.template_vertices.shape[0]
    seg = np.array([JOINT_NAMES.index(_segment_of_bone(label)) for label in labels])
    dense = np.zeros((V, len(JOINT_NAMES)))
    bi = model.vertex_bone_indices.numpy()
    bw = model.vertex_bone_weights.double().numpy()
    for k in range(bi.shape[1]):
        np.add.at(dense, (np.arange(V), seg[bi[:, k]]), bw[:, k])
    top = np.argsort(-dense, axis=1)[:, :4]
    w = np.take_along_axis(dense, top, axis=1)
    w = np.where(w > 1e-4, w, 0.0)
    w /= w.sum(1, keepdims=True)
    explained = (S[:components] ** 2).sum() / (S**2).sum()
    return {
        "mean": mean.reshape(-1, 3).astype(np.float32),
        "basis": basis.astype(np.float32),
        "num_vertices": np.int64(V),
        "faces": model.get_triangular_faces().numpy().astype(np.int32),
        "skin_joints": top.astype(np.uint8),
        "skin_weights": w.astype(np.float32),
        "explained_variance": np.float64(explained),
        "source": np.str_(f"anny=={anny.__version__}; {samples} phenotype samples (uniform; age in [0.6, 1]); seed {seed}; "
                          f"PCA {components} components ({100 * explained:.3f}% of variance)"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=400)
    parser.add_argument("--components", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    arrays = build(args.samples, args.components, args.seed)
    ASSET_PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(ASSET_PATH, **arrays)
    print(f"wrote {ASSET_PATH} ({ASSET_PATH.stat().st_size / 1e6:.2f} MB): {arrays['source']}")


if __name__ == "__main__":
    main()

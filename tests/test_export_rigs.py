"""Rig presets (`--rig`): names and hierarchy against the checked-in reference lists (tests/rigs/*.json, typed
from each tool's documentation), the T-pose rest, and the exact retarget: joints from the GLB's and the BVH's own
forward kinematics, and the GLB's skinned vertices, equal the canonical motion's within 1 mm."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_export_common import REPO, real_motion
from test_export_glb import _quat_to_rotmat, accessor, khronos_validate, read_glb

from diffopt_core.body.canonical import JOINT_INDEX, JOINT_NAMES, PARENTS
from diffopt_core.errors import ConfigError
from diffopt_core.io.bvh import forward_kinematics, load_bvh
from diffopt_core.io.bvh_writer import BvhConfig, export_bvh
from diffopt_core.io.glb import GlbConfig, body_mesh_for, export_glb
from diffopt_core.io.rigs import RIG_PRESETS, rig_preset
from diffopt_core.jobspec import RIGS, PipelineOptions

REFERENCE = REPO / "tests" / "rigs"
MM = 1e-3


def reference(rig: str) -> dict[str, str | None]:
    return json.loads((REFERENCE / f"{rig}.json").read_text())["bones"]


@pytest.fixture(scope="module", params=RIGS)
def glb(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path, dict, bytes]:
    path = tmp_path_factory.mktemp("rig") / f"{request.param}.glb"
    export_glb(real_motion(), path, config=GlbConfig(rig=request.param))
    gltf, binary = read_glb(path.read_bytes())
    return request.param, path, gltf, binary


def _glb_skeleton(gltf: dict) -> tuple[list[str], dict[int, int]]:
    """Tool bone names of the skin's joints (from asset.extras.bone_names) and node -> parent node."""
    rename = gltf["asset"]["extras"]["bone_names"]
    names = [rename.get(n["name"], n["name"]) for n in gltf["nodes"]]
    parent = {c: i for i, n in enumerate(gltf["nodes"]) for c in n.get("children", [])}
    return names, parent


def _glb_world(gltf: dict, binary: bytes) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Per skin joint node, (T, 3, 3) world rotation and (T, 3) world position from the node TRS tracks."""
    nodes, anim = gltf["nodes"], gltf["animations"][0]
    T = gltf["accessors"][anim["samplers"][0]["input"]]["count"]
    tracks = {(c["target"]["node"], c["target"]["path"]): accessor(gltf, binary, anim["samplers"][c["sampler"]]["output"])
              for c in anim["channels"]}
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    world_R, world_p = {}, {}
    for i in gltf["skins"][0]["joints"]:  # parents precede children
        t = tracks.get((i, "translation"), np.tile(nodes[i]["translation"], (T, 1))).astype(np.float64)
        q = tracks.get((i, "rotation"), np.tile(nodes[i].get("rotation", [0, 0, 0, 1]), (T, 1))).astype(np.float64)
        R = _quat_to_rotmat(q)
        if i in parent:
            k = parent[i]
            world_p[i], world_R[i] = world_p[k] + np.einsum("tij,tj->ti", world_R[k], t), world_R[k] @ R
        else:
            world_p[i], world_R[i] = t, R
    return world_R, world_p


def test_glb_names_and_hierarchy_are_the_reference_lists(glb: tuple[str, Path, dict, bytes]) -> None:
    rig, _, gltf, _ = glb
    names, parent = _glb_skeleton(gltf)
    joints = gltf["skins"][0]["joints"]
    got = {names[i]: (names[parent[i]] if i in parent else None) for i in joints}
    assert got == reference(rig)
    assert len(joints) == len(reference(rig))
    node_names = [n["name"] for n in gltf["nodes"]]
    assert len(set(node_names)) == len(node_names)
    assert all(c.isascii() and (c.isalnum() or c == "_") for n in node_names for c in n)
    assert gltf["asset"]["extras"]["rig"] == rig


def test_glb_retarget_is_exact_and_the_rest_is_a_tpose(glb: tuple[str, Path, dict, bytes]) -> None:
    rig, _, gltf, binary = glb
    m = real_motion()
    names, _ = _glb_skeleton(gltf)
    _, world_p = _glb_world(gltf, binary)
    bones = rig_preset(rig).bone_names
    joints = np.stack([world_p[names.index(bones[j])] for j in JOINT_NAMES], axis=1)
    err = np.abs(joints - m.joints_world).max()
    assert err < MM, f"{rig}: joints off by {err * 1000:.3f} mm"
    if not rig_preset(rig).tpose:
        return
    rest = {n: np.zeros(3) for n in names}  # the nodes' rest (default) pose, world
    parent = {c: i for i, n in enumerate(gltf["nodes"]) for c in n.get("children", [])}
    for i in gltf["skins"][0]["joints"]:
        rest[names[i]] = (rest[names[parent[i]]] if i in parent else 0) + np.array(gltf["nodes"][i]["translation"])
        assert "rotation" not in gltf["nodes"][i], "rest frames are world-aligned"
    p = {j: rest[bones[j]] for j in JOINT_NAMES}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        sh, el, wr = p[f"{side}_shoulder"], p[f"{side}_elbow"], p[f"{side}_wrist"]
        assert np.allclose([el[1], wr[1], el[2], wr[2]], [sh[1], sh[1], sh[2], sh[2]], atol=1e-6), "arms level"
        assert sign * (wr[0] - el[0]) > 0.15 and sign * (el[0] - sh[0]) > 0.15
        hip, knee, ankle, ball = p[f"{side}_hip"], p[f"{side}_knee"], p[f"{side}_ankle"], p[f"{side}_foot"]
        assert np.allclose([knee[0], ankle[0], knee[2], ankle[2]], [hip[0], hip[0], hip[2], hip[2]], atol=1e-6)
        assert abs(ball[0] - ankle[0]) < 1e-6 and ball[2] - ankle[2] > 0.08, "feet forward"


def test_glb_skinned_vertices_deform_as_the_canonical_mesh(glb: tuple[str, Path, dict, bytes]) -> None:
    """Linear blend skinning from the GLB's own POSITION, JOINTS_0, WEIGHTS_0, inverse bind matrices and node
    tracks equals the canonical skinning of the body mesh on every 10th frame."""
    rig, _, gltf, binary = glb
    m = real_motion()
    mesh = body_mesh_for(m)
    prim = gltf["meshes"][0]["primitives"][0]["attributes"]
    verts = accessor(gltf, binary, prim["POSITION"]).astype(np.float64)
    jt, wt = accessor(gltf, binary, prim["JOINTS_0"]), accessor(gltf, binary, prim["WEIGHTS_0"]).astype(np.float64)
    ibm = accessor(gltf, binary, gltf["skins"][0]["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    skin = gltf["skins"][0]["joints"]
    world_R, world_p = _glb_world(gltf, binary)
    # canonical reference: global rotations by FK, v' = sum_j w_j (G_j (v - r_j) + p_j)
    G = np.empty_like(m.local_rotmats)
    for j, k in enumerate(PARENTS):
        G[:, j] = m.local_rotmats[:, j] if k < 0 else G[:, k] @ m.local_rotmats[:, j]
    sj, sw = np.asarray(mesh.skin_joints), np.clip(np.asarray(mesh.skin_weights, dtype=np.float64), 0, None)
    sw = sw / sw.sum(1, keepdims=True)
    v0 = np.asarray(mesh.vertices, dtype=np.float64)
    worst = 0.0
    for t in range(0, m.num_frames, 10):
        M = np.tile(np.eye(4), (len(skin), 1, 1))
        for s, node in enumerate(skin):
            M[s, :3, :3], M[s, :3, 3] = world_R[node][t], world_p[node][t]
        S = M @ ibm.astype(np.float64)  # (B, 4, 4)
        ours = np.einsum("vk,vkij,vj->vi", wt, S[jt][..., :3, :], np.c_[verts, np.ones(len(verts))])
        ref = np.einsum("vk,vkij,vkj->vi", sw, G[t][sj], v0[:, None] - m.rest_joints[sj]) + \
            np.einsum("vk,vki->vi", sw, m.joints_world[t][sj])
        worst = max(worst, float(np.linalg.norm(ours - ref, axis=1).max()))
    assert worst < MM, f"{rig}: skinned vertices off by {worst * 1000:.3f} mm"


def test_khronos_validator_accepts_every_rig(glb: tuple[str, Path, dict, bytes]) -> None:
    report = khronos_validate(glb[1])
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, json.dumps(issues["messages"], indent=1)


@pytest.mark.parametrize("rig", RIGS)
@pytest.mark.parametrize("tpose_frame", [False, True])
def test_bvh_names_hierarchy_and_exact_retarget(tmp_path: Path, rig: str, tpose_frame: bool) -> None:
    m = real_motion()
    path = tmp_path / "motion.bvh"
    export_bvh(m, path, BvhConfig(rig=rig, tpose_frame=tpose_frame), body_mesh_for(m))
    bvh = load_bvh(path)
    ref = reference(rig)
    preset = rig_preset(rig)
    ends = {name: parent for name, parent, _ in preset.end_bones}
    want = {n: (None if p == preset.root else p) for n, p in ref.items() if n != preset.root and n not in ends}
    got = {n: (bvh.names[p] if p >= 0 else None) for n, p, e in zip(bvh.names, bvh.parents, bvh.is_end_site)
           if not e}
    assert got == want
    for name, parent in ends.items():  # Mixamo's end bones are the End Sites of their parents
        assert bvh.is_end_site[bvh.names.index(preset.bone_names[parent] + "_End")]
    first = int(tpose_frame)
    assert bvh.num_frames == m.num_frames + first
    idx = [bvh.index(preset.bone_names[j]) for j in JOINT_NAMES]
    for mode in ("replace", "add"):
        joints = forward_kinematics(bvh, scale=0.01, translation=mode)
        err = np.abs(joints[first:, idx] - m.joints_world).max()
        assert err < MM, f"{rig}/{mode}: {err * 1000:.3f} mm"
    if tpose_frame:
        assert np.allclose(bvh.local_rotations[0], np.eye(3), atol=1e-9)
        meta = json.loads((tmp_path / "motion.bvh.json").read_text())
        assert (meta["rig"], meta["tpose_frame"], meta["motion_first_frame"], meta["frames"]) == \
            (rig, True, 1, m.num_frames + 1)


def test_toe_bones_and_end_bones() -> None:
    """The canonical foot joint is the ball of the foot (ahead of and below the ankle): every preset's toe bone."""
    rest = real_motion().rest_joints
    for side in ("left", "right"):
        ankle, ball = rest[JOINT_INDEX[f"{side}_ankle"]], rest[JOINT_INDEX[f"{side}_foot"]]
        assert ball[2] - ankle[2] > 0.1 and ball[1] < ankle[1]
    toes = {rig: p.bone_names["left_foot"] for rig, p in RIG_PRESETS.items()}
    assert toes == {"canonical": "left_foot", "mixamo": "mixamorig:LeftToeBase", "ue5": "ball_l",
                    "unity-humanoid": "LeftToes"}


def test_an_unknown_rig_is_refused() -> None:
    with pytest.raises(ConfigError, match="unknown rig 'maya'"):
        rig_preset("maya")
    with pytest.raises(ConfigError, match="unknown rig"):
        PipelineOptions(rig="maya").validate()
    with pytest.raises(ConfigError, match="unknown rig"):
        export_glb(real_motion(), Path("/nonexistent/x.glb"), config=GlbConfig(rig="maya"))

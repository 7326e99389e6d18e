"""GLB export: the Khronos glTF-Validator on a real motion, and the file's contents decoded and checked."""

from __future__ import annotations

import json
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_export_common import REPO, SHARED_DATA, node_path, real_motion

from diffopt_core.body.canonical import JOINT_NAMES, PARENTS
from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.io.glb import GlbConfig, SkinnedMesh, body_mesh_for, export_glb, to_glb_bytes

_VALIDATE_JS = """
const fs = require('fs');
const validator = require(require('path').join(process.argv[1], 'node_modules', 'gltf-validator'));
validator.validateBytes(new Uint8Array(fs.readFileSync(process.argv[2])), {maxIssues: 200})
  .then((r) => { console.log(JSON.stringify(r)); })
  .catch((e) => { console.error(String(e)); process.exit(3); });
"""
_TYPES = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def khronos_validate(path: Path) -> dict:
    node = node_path()
    assert node, "Node.js is required for the glTF-Validator test (apt-get install nodejs npm)"
    assert (REPO / "node_modules" / "gltf-validator").is_dir(), "run `npm ci` at the repository root"
    out = subprocess.run([node, "-e", _VALIDATE_JS, str(REPO), str(path)], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def read_glb(data: bytes) -> tuple[dict, bytes]:
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, total) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON" and jlen % 4 == 0
    gltf = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    assert btype == b"BIN\x00"
    return gltf, data[28 + jlen:28 + jlen + blen]


def accessor(gltf: dict, binary: bytes, index: int) -> np.ndarray:
    acc = gltf["accessors"][index]
    view = gltf["bufferViews"][acc["bufferView"]]
    width = _WIDTH[acc["type"]]
    arr = np.frombuffer(binary, dtype=_TYPES[acc["componentType"]], count=acc["count"] * width,
                        offset=view.get("byteOffset", 0) + acc.get("byteOffset", 0))
    return arr.reshape(acc["count"], width)


def _quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                     2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                     2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1).reshape(q.shape[:-1] + (3, 3))


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, bytes]:
    path = tmp_path_factory.mktemp("glb") / "motion.glb"
    size = export_glb(real_motion(), path)
    assert size == path.stat().st_size
    gltf, binary = read_glb(path.read_bytes())
    return path, gltf, binary


def test_khronos_validator_reports_no_errors_or_warnings(exported: tuple[Path, dict, bytes]) -> None:
    report = khronos_validate(exported[0])
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, json.dumps(issues["messages"], indent=1)
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasSkins"] and info["maxInfluences"] == 4


@pytest.mark.slow
def test_khronos_validator_on_a_real_fit(tmp_path: Path) -> None:
    """A short real fit (the benchmark's scenario of a real walk, few iterations) exports a clean GLB."""
    import torch

    from diffopt_core.eval.clips import load_mocap_clip
    from diffopt_core.eval.scenario import make_scenario
    from diffopt_core.eval.scenario_config import scenario_preset
    from diffopt_core.fit.config import fit_preset
    from diffopt_core.fit.optimize import fit

    torch.set_num_threads(1)
    clip = load_mocap_clip(SHARED_DATA / "mocap" / "bandai" / "dataset-2" / "dataset-2_walk_exhausted_003.bvh.gz")
    scenario = make_scenario(clip, scenario_preset("emdb-like"), 0, 0, 30)
    motion = fit(scenario.bundle, fit_preset("fast", iters={"warmup": 10, "guidance": 0, "finetune": 10})).motion
    export_glb(motion, tmp_path / "fit.glb")
    issues = khronos_validate(tmp_path / "fit.glb")["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, json.dumps(issues["messages"], indent=1)
    gltf, _ = read_glb((tmp_path / "fit.glb").read_bytes())
    assert gltf["asset"]["extras"]["frames"] == 30 and gltf["asset"]["extras"]["body_model"] == motion.body_model


def test_validator_catches_a_broken_file(tmp_path: Path) -> None:
    """The validator run above can fail: a non-unit quaternion in the animation is an error."""
    data = bytearray(to_glb_bytes(real_motion(), body_mesh_for(real_motion()), GlbConfig(include_camera=False)))
    gltf, binary = read_glb(bytes(data))
    sampler = next(s for c, s in zip(gltf["animations"][0]["channels"], gltf["animations"][0]["samplers"])
                   if c["target"]["path"] == "rotation")
    view = gltf["bufferViews"][gltf["accessors"][sampler["output"]]["bufferView"]]
    offset = len(data) - len(binary) + view["byteOffset"]  # the binary chunk ends the file
    struct.pack_into("<f", data, offset, 3.0)
    (tmp_path / "bad.glb").write_bytes(bytes(data))
    issues = khronos_validate(tmp_path / "bad.glb")["issues"]
    codes = {m["code"] for m in issues["messages"]}
    assert "ACCESSOR_ANIMATION_SAMPLER_OUTPUT_NON_NORMALIZED_QUATERNION" in codes


def test_animated_skeleton_reproduces_the_motion_joints(exported: tuple[Path, dict, bytes]) -> None:
    """FK over the GLB's node TRS tracks gives the motion's world joints (float32 precision)."""
    _, gltf, binary = exported
    m = real_motion()
    nodes = gltf["nodes"]
    names = [n["name"] for n in nodes]
    anim = gltf["animations"][0]
    times = accessor(gltf, binary, anim["samplers"][0]["input"])[:, 0]
    assert np.allclose(times, np.arange(m.num_frames) / m.fps, atol=1e-6)
    assert all(s["input"] == anim["samplers"][0]["input"] for s in anim["samplers"])
    T = len(times)
    tracks = {(c["target"]["node"], c["target"]["path"]): accessor(gltf, binary, anim["samplers"][c["sampler"]]["output"])
              for c in anim["channels"]}
    translated = {names[n] for n, p in tracks if p == "translation"}
    assert translated == {"root", "pelvis", "camera"}
    root, pelvis = names.index("root"), names.index("pelvis")
    assert np.allclose(tracks[(root, "translation")][:, 1], 0.0), "the root bone stays on the floor"
    world_R, world_p = {}, {}
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    for i in [root] + [names.index(j) for j in JOINT_NAMES]:
        t = tracks.get((i, "translation"), np.tile(nodes[i]["translation"], (T, 1))).astype(np.float64)
        q = tracks.get((i, "rotation"), np.tile(nodes[i].get("rotation", [0, 0, 0, 1]), (T, 1))).astype(np.float64)
        R = _quat_to_rotmat(q)
        if i in parent:
            k = parent[i]
            world_p[i] = world_p[k] + np.einsum("tij,tj->ti", world_R[k], t)
            world_R[i] = world_R[k] @ R
        else:
            world_p[i], world_R[i] = t, R
    joints = np.stack([world_p[names.index(j)] for j in JOINT_NAMES], axis=1)
    assert np.abs(joints - m.joints_world).max() < 1e-4
    assert parent[pelvis] == root
    for j, name in enumerate(JOINT_NAMES[1:], start=1):
        assert parent[names.index(name)] == names.index(JOINT_NAMES[PARENTS[j]])


def test_quaternions_are_unit_and_sign_continuous(exported: tuple[Path, dict, bytes]) -> None:
    _, gltf, binary = exported
    anim = gltf["animations"][0]
    for c in anim["channels"]:
        if c["target"]["path"] != "rotation":
            continue
        q = accessor(gltf, binary, anim["samplers"][c["sampler"]]["output"]).astype(np.float64)
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
        assert ((q[1:] * q[:-1]).sum(1) > 0).all(), f"sign flip in node {c['target']['node']}"


def test_skin_mesh_names_and_metadata(exported: tuple[Path, dict, bytes]) -> None:
    _, gltf, binary = exported
    m = real_motion()
    names = [n["name"] for n in gltf["nodes"]]
    assert len(set(names)) == len(names) and all(n.isascii() and not set(n) & set(".:[]/ ") for n in names)
    skin = gltf["skins"][0]
    assert [names[j] for j in skin["joints"]] == ["root", *JOINT_NAMES]
    body = gltf["nodes"][names.index("body")]
    assert set(body) == {"name", "mesh", "skin"}, "the skinned mesh node carries no transform"
    assert names.index("body") in gltf["scenes"][0]["nodes"] and names.index("root") in gltf["scenes"][0]["nodes"]
    prim = gltf["meshes"][body["mesh"]]["primitives"][0]
    joints = accessor(gltf, binary, prim["attributes"]["JOINTS_0"])
    weights = accessor(gltf, binary, prim["attributes"]["WEIGHTS_0"]).astype(np.float64)
    assert (weights >= 0).all() and np.allclose(weights.sum(1), 1.0, atol=1e-6)
    assert (joints[weights == 0] == 0).all()
    for row_j, row_w in zip(joints, weights):
        used = row_j[row_w > 0]
        assert len(set(used.tolist())) == len(used)
    ibm = accessor(gltf, binary, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    assert np.allclose(ibm[1:, :3, 3], -m.rest_joints, atol=1e-6) and np.allclose(ibm[:, :3, :3], np.eye(3))
    pos = accessor(gltf, binary, prim["attributes"]["POSITION"])
    assert pos[:, 1].min() > -0.05 and 1.3 < pos[:, 1].max() < 2.2, "rest mesh stands on the floor, +Y up, metres"
    extras = gltf["asset"]["extras"]
    assert extras["fps"] == m.fps and extras["frames"] == m.num_frames
    assert (extras["up_axis"], extras["units"], extras["body_model"]) == ("Y", "m", m.body_model)
    assert extras["software_version"] == m.software_version


def test_camera_node_is_the_opencv_camera_converted(exported: tuple[Path, dict, bytes]) -> None:
    """The glTF camera looks down its -Z: at every frame that axis points at where the OpenCV camera looks."""
    _, gltf, binary = exported
    m = real_motion()
    names = [n["name"] for n in gltf["nodes"]]
    cam = names.index("camera")
    anim = gltf["animations"][0]
    out = {c["target"]["path"]: accessor(gltf, binary, anim["samplers"][c["sampler"]]["output"]).astype(np.float64)
           for c in anim["channels"] if c["target"]["node"] == cam}
    R = _quat_to_rotmat(out["rotation"])
    centre = -np.einsum("tji,tj->ti", m.cam_R, m.cam_t)
    assert np.allclose(out["translation"], centre, atol=1e-4)
    assert np.allclose(-R[:, :, 2], m.cam_R[:, 2, :], atol=1e-5), "glTF -Z = OpenCV +Z (forward)"
    assert np.allclose(R[:, :, 1], -m.cam_R[:, 1, :], atol=1e-5), "glTF +Y = OpenCV -Y (up)"
    persp = gltf["cameras"][0]["perspective"]
    assert abs(persp["yfov"] - 2 * np.arctan(360 / 1000)) < 1e-9 and abs(persp["aspectRatio"] - 1280 / 720) < 1e-9


def test_options_and_bad_input(tmp_path: Path) -> None:
    m = real_motion()
    mesh = body_mesh_for(m)
    gltf, _ = read_glb(to_glb_bytes(m, mesh, GlbConfig(include_camera=False, include_ground=False)))
    assert "cameras" not in gltf and [n["name"] for n in gltf["nodes"]][-1] == "body"
    with pytest.raises(ConfigError, match="znear"):
        to_glb_bytes(m, mesh, GlbConfig(znear_m=0.0))
    short = type("M", (), {**vars(m), "local_rotmats": m.local_rotmats[:1], "root_trans": m.root_trans[:1]})
    with pytest.raises(FormatError, match="at least 2 frames"):
        to_glb_bytes(short, mesh)
    broken = SkinnedMesh(mesh.vertices, mesh.faces, mesh.skin_joints[:10], mesh.skin_weights)
    with pytest.raises(FormatError, match="skin joints and weights"):
        to_glb_bytes(m, broken)
    mirrored = m.cam_R.copy()
    mirrored[7] = mirrored[7] * np.array([-1.0, 1.0, 1.0])[:, None]
    with pytest.raises(FormatError, match="cam_R: 1 matrices are not rotations"):
        to_glb_bytes(type("M", (), {**vars(m), "cam_R": mirrored}), mesh)
    other = type("M", (), {**vars(m), "rest_joints": m.rest_joints * 1.1})
    with pytest.raises(FormatError, match="limit 2 cm"):
        body_mesh_for(other)


def test_messy_skin_weights_are_cleaned() -> None:
    """Repeated joints, negative and unnormalised weights are fixed into valid glTF influences."""
    m = real_motion()
    mesh = body_mesh_for(m)
    sj = mesh.skin_joints.copy()
    sw = mesh.skin_weights.copy() * 3.0
    sj[:, 1] = sj[:, 0]  # a joint repeated in every vertex
    sw[:5, 2] = -0.2
    sw[5] = 0.0  # a vertex with no weight follows the pelvis
    gltf, binary = read_glb(to_glb_bytes(m, SkinnedMesh(mesh.vertices, mesh.faces, sj, sw)))
    prim = gltf["meshes"][0]["primitives"][0]
    j = accessor(gltf, binary, prim["attributes"]["JOINTS_0"])
    w = accessor(gltf, binary, prim["attributes"]["WEIGHTS_0"]).astype(np.float64)
    assert (w >= 0).all() and np.allclose(w.sum(1), 1.0, atol=1e-6)
    assert j[5, 0] == 1 and w[5, 0] == 1.0
    for row_j, row_w in zip(j, w):
        assert len(set(row_j[row_w > 0].tolist())) == int((row_w > 0).sum())

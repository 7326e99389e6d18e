"""SMPL-family bodies: `diffopt body import-smpl` on a model file in SMPL's own layout (pickled with chumpy and
scipy objects, as distributed, or as .npz), the fit and the GLB on that body, and SMPL T-pose rotations on the
shipped A-pose body.

No SMPL file may ship here, so the model is made in SMPL's layout from the shipped body posed into a T-pose:
24 joints (two hand joints under the wrists), an affine J_regressor, shape directions, skin weights and faces.
"""

from __future__ import annotations

import io
import json
import pickle
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import bundle_bytes
from diffopt_core.body.canonical import JOINT_INDEX, NUM_JOINTS, PARENTS
from diffopt_core.body.model import BODY_MODEL_NAME, SMPL_T_POSE, body_for, load_body
from diffopt_core.body.rest_pose import from_t_pose, t_pose_alignment
from diffopt_core.body.smpl import read_smpl_model
from diffopt_core.cli import main
from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.io.bundle import load_bundle

SMPL_PARENTS = np.array([2**32 - 1, *PARENTS[1:], JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]])


def _t_pose(body, rest: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The body's mean-shape mesh and joints posed into the T-pose."""
    eye = torch.eye(3, dtype=rest.dtype).repeat(1, NUM_JOINTS, 1, 1)
    R = from_t_pose(eye, t_pose_alignment(rest))
    origin = torch.zeros(1, 3, dtype=rest.dtype)
    joints, _ = body.forward_kinematics(R, origin, rest)
    return body.skin(R, origin)[0], joints[0]


def _affine_regressor(verts: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(J, V) rows of 4 affine weights over each target's nearest vertices that reproduce the target exactly."""
    reg = np.zeros((targets.shape[0], verts.shape[0]))
    for j, x in enumerate(targets):
        near = np.argsort(np.linalg.norm(verts - x, axis=1))[:12]
        A = np.vstack((verts[near].T, np.ones(len(near))))
        reg[j, near] = np.linalg.lstsq(A, np.append(x, 1.0), rcond=None)[0]
    return reg


@pytest.fixture(scope="module")
def smpl_like() -> dict[str, np.ndarray]:
    body = load_body()
    rest = body.rest_joints().double()
    v, joints_t = (a.numpy() for a in _t_pose(body, rest))
    hands = joints_t[[JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]]] + [[0.08, 0, 0], [-0.08, 0, 0]]
    J_reg = _affine_regressor(v, np.concatenate((joints_t, hands)))
    dirs = body.basis[:, : body.num_vertices].double().numpy().transpose(1, 2, 0) * 0.5  # (V, 3, S)
    dense = np.zeros((body.num_vertices, 24))
    np.add.at(dense, (np.arange(body.num_vertices)[:, None], body.skin_joints.astype(int)), body.skin_weights)
    for wrist, hand in ((JOINT_INDEX["left_wrist"], 22), (JOINT_INDEX["right_wrist"], 23)):
        dense[:, hand] = 0.5 * dense[:, wrist]
        dense[:, wrist] *= 0.5
    head = joints_t[JOINT_INDEX["head"]]
    idx = np.nonzero((np.linalg.norm(v - head, axis=1) < 0.16) & (v[:, 1] > head[1]))[0]
    left_ear, right_ear, nose = idx[np.argmax(v[idx, 0])], idx[np.argmin(v[idx, 0])], idx[np.argmax(v[idx, 2])]
    return {"v_template": v, "shapedirs": dirs, "J_regressor": J_reg, "weights": dense,
            "f": body.faces.astype(np.uint32), "kintree_table": np.stack((SMPL_PARENTS, np.arange(24))),
            "posedirs": np.zeros((3, 3, 1)), "face_ids": np.array([nose, right_ear, left_ear, right_ear, left_ear])}


def _fake_chumpy_and_scipy(monkeypatch: pytest.MonkeyPatch) -> tuple[type, type]:
    """Stand-ins registered as chumpy.ch.Ch and scipy.sparse._csc.csc_matrix, pickled the way the real ones are."""
    ch_mod, csc_mod = types.ModuleType("chumpy.ch"), types.ModuleType("scipy.sparse._csc")

    class Ch:  # what chumpy pickles: its __dict__ minus _parents and _cache, the value under `x`
        def __init__(self, x: np.ndarray) -> None:
            self.x, self._dirty_vars, self._itr, self._make_dense, self._depends_on_deps = x, set(), None, None, {}

    class csc_matrix:  # noqa: N801 (scipy's name)
        def __init__(self, dense: np.ndarray) -> None:
            cols = [np.nonzero(dense[:, c])[0] for c in range(dense.shape[1])]
            self._shape, self.indices = dense.shape, np.concatenate(cols).astype(np.int32)
            self.indptr = np.concatenate(([0], np.cumsum([len(c) for c in cols]))).astype(np.int32)
            self.data = np.concatenate([dense[c, i] for i, c in enumerate(cols)])

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    csc_matrix.__module__, csc_matrix.__qualname__ = "scipy.sparse._csc", "csc_matrix"
    ch_mod.Ch, csc_mod.csc_matrix = Ch, csc_matrix
    parents = ["chumpy"]
    try:
        import scipy.sparse  # noqa: F401
    except ImportError:
        parents += ["scipy", "scipy.sparse"]
    for name in parents:
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    monkeypatch.setitem(sys.modules, "chumpy.ch", ch_mod)
    monkeypatch.setitem(sys.modules, "scipy.sparse._csc", csc_mod)
    return Ch, csc_matrix


def _pickle_like_smpl(model: dict[str, np.ndarray], protocol: int, monkeypatch: pytest.MonkeyPatch) -> bytes:
    """Pickle `model` the way SMPL's files are: shapedirs as a chumpy.ch.Ch, J_regressor as a scipy CSC matrix."""
    Ch, csc_matrix = _fake_chumpy_and_scipy(monkeypatch)
    doc = {k: a for k, a in model.items() if k != "face_ids"}
    doc.update(shapedirs=Ch(model["shapedirs"]), J_regressor=csc_matrix(model["J_regressor"]), bs_style="lbs")
    return pickle.dumps(doc, protocol=protocol)


@pytest.mark.parametrize("protocol", [0, 2])
def test_pickled_model_reads_without_chumpy_or_scipy(smpl_like: dict, tmp_path: Path, protocol: int,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "SMPL_TEST.pkl"
    path.write_bytes(_pickle_like_smpl(smpl_like, protocol, monkeypatch))
    monkeypatch.delitem(sys.modules, "chumpy.ch")
    monkeypatch.delitem(sys.modules, "chumpy")
    model = read_smpl_model(path)
    np.testing.assert_array_equal(model["shapedirs"], smpl_like["shapedirs"])
    np.testing.assert_allclose(model["J_regressor"], smpl_like["J_regressor"], atol=1e-15)
    assert model["bs_style"] == "lbs"


def test_a_model_file_cannot_run_code(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    class Evil:
        def __reduce__(self):  # noqa: ANN204
            return (print, ("pwned",))

    (tmp_path / "evil.pkl").write_bytes(pickle.dumps({"v_template": Evil()}))
    with pytest.raises(FormatError, match="refusing to load builtins.print"):
        read_smpl_model(tmp_path / "evil.pkl")
    _, csc_matrix = _fake_chumpy_and_scipy(monkeypatch)
    corrupt = csc_matrix(np.eye(3))
    corrupt.indptr = corrupt.indptr[:-1]
    (tmp_path / "bad_csc.pkl").write_bytes(pickle.dumps({"J_regressor": corrupt}, protocol=2))
    with pytest.raises(FormatError, match=r"sparse matrix of shape \(3, 3\) with 3 column pointers"):
        read_smpl_model(tmp_path / "bad_csc.pkl")
    (tmp_path / "partial.npz").write_bytes(_npz({"v_template": np.zeros((3, 3))}))
    with pytest.raises(FormatError, match="missing shapedirs, J_regressor, weights, f, kintree_table"):
        read_smpl_model(tmp_path / "partial.npz")


def _npz(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def test_smplx_npz_with_object_members_and_expression_directions(smpl_like: dict, tmp_path: Path) -> None:
    """smplx's .npz files also hold object arrays (joint2num, part2num) that must not be unpickled, and SMPL-X's
    shapedirs end with expression directions, which are not body shape."""
    from diffopt_core.body.smpl import shape_columns, smpl_asset

    arrays = {k: a for k, a in smpl_like.items() if k != "face_ids"}
    arrays["joint2num"] = np.array({"pelvis": 0}, dtype=object)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    (tmp_path / "SMPLX_like.npz").write_bytes(buf.getvalue())
    model = read_smpl_model(tmp_path / "SMPLX_like.npz")
    assert "joint2num" not in model and len(model["sha1"]) == 40
    assert (shape_columns(10475, 400), shape_columns(10475, 20), shape_columns(6890, 300)) == (300, 10, 300)
    with pytest.raises(ConfigError, match="components must be at least 1"):
        smpl_asset(model, "x", components=0, face_vertices=tuple(smpl_like["face_ids"]))


@pytest.fixture(scope="module")
def installed(smpl_like: dict, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`diffopt body import-smpl` of the SMPL-layout model into a body folder; returns the folder."""
    folder = tmp_path_factory.mktemp("bodies")
    model = tmp_path_factory.mktemp("model") / "model.npz"
    model.write_bytes(_npz({k: a for k, a in smpl_like.items() if k != "face_ids"}))
    ids = [str(i) for i in smpl_like["face_ids"]]
    assert main(["body", "import-smpl", str(model), "--name", "smpl-test", "--out", str(folder / "smpl-test.npz"),
                 "--face-vertices", *ids]) == 0
    return folder


def test_imported_asset_follows_the_model_definition(smpl_like: dict, installed: Path) -> None:
    body = load_body(str(installed / "smpl-test.npz"))
    assert (body.name, body.rest_pose, body.num_shape) == ("smpl-test", SMPL_T_POSE, 10)
    assert "do not redistribute" in body.licence
    beta = torch.linspace(-1.5, 1.5, 10, dtype=torch.float64)
    verts = smpl_like["v_template"] + np.einsum("vcs,s->vc", smpl_like["shapedirs"], beta.numpy())
    joints = smpl_like["J_regressor"][:NUM_JOINTS] @ verts
    lowest = int(np.argmin(smpl_like["v_template"][:, 1]))
    shift = np.array([joints[0, 0], verts[lowest, 1], joints[0, 2]])
    np.testing.assert_allclose(body.rest_joints(beta).numpy(), joints - shift, atol=2e-5)
    np.testing.assert_allclose(body.rest_vertices(beta).numpy(), verts - shift, atol=2e-5)
    mean_v = body.rest_vertices().numpy()
    assert abs(mean_v[:, 1].min()) < 1e-6 and np.abs(body.rest_joints()[0, [0, 2]].numpy()).max() < 1e-6
    wrist_arm = body.rest_joints()[JOINT_INDEX["left_wrist"]] - body.rest_joints()[JOINT_INDEX["left_shoulder"]]
    assert abs(float(wrist_arm[1])) < 1e-3 and float(wrist_arm[0]) > 0.4  # a T-pose: the arm is horizontal
    face = body.rest_face_points().numpy()
    assert face[3, 0] > 0 > face[4, 0] and face[1, 0] >= face[2, 0]  # COCO left ear / eye on the left (+x)
    assert body.skin_joints.max() < NUM_JOINTS  # hand joints folded onto the wrists
    np.testing.assert_allclose(body.skin_weights.sum(1), 1.0, atol=1e-5)


@pytest.mark.slow
def test_fit_and_glb_on_the_imported_body(installed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from test_export_glb import khronos_validate

    from diffopt_core.io.glb import body_mesh_for, export_glb
    from diffopt_core.io.motion import load_motion

    (tmp_path / "in.npz").write_bytes(bundle_bytes(frames=20))
    monkeypatch.setenv("DIFFOPT_BODY_DIR", str(installed))
    assert main(["fit", str(tmp_path / "in.npz"), "--out", str(tmp_path / "fit"), "--body", "smpl-test",
                 "--iters", "3", "2", "2", "--no-prior", "--quiet"]) == 0
    motion = load_motion(tmp_path / "fit" / "motion.npz")
    report = json.loads((tmp_path / "fit" / "report.json").read_text())
    assert motion.body_model == "smpl-test" and report["fit"]["body"]["rest_pose"] == SMPL_T_POSE
    smpl = body_for(motion.body_model, installed)  # found by the name the motion records
    np.testing.assert_allclose(motion.rest_joints, smpl.rest_joints().numpy(), atol=1e-6)
    export_glb(motion, tmp_path / "smpl.glb", body_mesh_for(motion, smpl))
    issues = khronos_validate(tmp_path / "smpl.glb")["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]

    with pytest.raises(ConfigError, match="body model 'smpl-test' is not installed.*import-smpl"):
        export_glb(motion, tmp_path / "again.glb")  # the default body folder does not have it
    assert not (tmp_path / "again.glb").exists()
    with pytest.raises(FormatError, match="fitted with body 'smpl-test', not 'anny-canonical-22'"):
        body_mesh_for(motion, load_body())


def test_smpl_rotations_pose_the_a_pose_body_like_a_t_posed_skeleton() -> None:
    """theta relative to the T-pose, converted onto the A-pose rest, gives the same joint positions as theta on a
    T-posed skeleton with the same bones; zero rotations give horizontal arms."""
    body = load_body()
    rest = body.rest_joints().double()
    gen = torch.Generator().manual_seed(0)
    aa = 0.6 * torch.randn(5, NUM_JOINTS, 3, generator=gen, dtype=torch.float64)
    from diffopt_core.geometry.rotations import axis_angle_to_rotmat

    theta = axis_angle_to_rotmat(aa)
    A = t_pose_alignment(rest)
    eye = torch.eye(3, dtype=rest.dtype).repeat(1, NUM_JOINTS, 1, 1)
    t_rest, _ = body.forward_kinematics(from_t_pose(eye, A), torch.zeros(1, 3, dtype=rest.dtype), rest)
    on_t, _ = body.forward_kinematics(theta, torch.zeros(5, 3, dtype=rest.dtype), t_rest[0])
    on_a, _ = body.forward_kinematics(body.rotations_from(theta, SMPL_T_POSE, rest), torch.zeros(5, 3,
                                      dtype=rest.dtype), rest)
    torch.testing.assert_close(on_a, on_t, atol=1e-9, rtol=0)
    from diffopt_core.body.rest_pose import to_t_pose

    torch.testing.assert_close(to_t_pose(from_t_pose(theta, A), A), theta, atol=1e-12, rtol=0)
    arm = t_rest[0, JOINT_INDEX["right_wrist"]] - t_rest[0, JOINT_INDEX["right_shoulder"]]
    assert abs(float(arm[1])) < 1e-9 and float(arm[0]) < -0.5


def test_smpl_axis_angle_bundles_are_tagged_and_converted(tmp_path: Path) -> None:
    from diffopt_core.fit.start import prepare_start

    T = 6
    rot = load_bundle_bytes(tmp_path, bundle_bytes(frames=T)).init_local_rotmats
    aa = np.zeros((T, 24, 3))
    aa[:, 0] = [0, 0, np.pi]  # upright in the camera frame (+Y down), facing the camera
    raw = {k: v for k, v in np.load(io.BytesIO(bundle_bytes(frames=T))).items() if k != "init_local_rotmats"}
    bundle = load_bundle_bytes(tmp_path, _npz({**raw, "smpl_pose_aa": aa}))
    assert bundle.init_rest_pose == SMPL_T_POSE
    np.testing.assert_allclose(bundle.init_local_rotmats[:, 0], rot[:, 0], atol=1e-12)
    start = prepare_start(bundle, load_body())
    joints, _ = load_body().forward_kinematics(start.theta_init, start.x_init, start.rest_joints)
    arm = joints[:, JOINT_INDEX["left_wrist"]] - joints[:, JOINT_INDEX["left_shoulder"]]
    assert float(arm[:, 1].abs().max()) < 0.02  # SMPL's zero pose: arms out, not hanging in the A-pose
    assert load_bundle_bytes(tmp_path, _npz({**raw, "init_local_rotmats": rot})).init_rest_pose == "a-pose"
    with pytest.raises(Exception, match="'init_rest_pose' is 'x-pose', expected one of a-pose, smpl-t-pose, body"):
        load_bundle_bytes(tmp_path, _npz({**raw, "init_local_rotmats": rot, "init_rest_pose": np.str_("x-pose")}))


def load_bundle_bytes(tmp_path: Path, data: bytes):  # noqa: ANN201
    path = tmp_path / "b.npz"
    path.write_bytes(data)
    return load_bundle(path)


def test_body_names_resolve_only_to_installed_assets(tmp_path: Path) -> None:
    assert body_for(None).name == body_for(BODY_MODEL_NAME, tmp_path).name == BODY_MODEL_NAME
    with pytest.raises(ConfigError, match=f"is not installed: looked for {tmp_path}/smpl-x.npz"):
        body_for("smpl-x", tmp_path)
    with pytest.raises(ConfigError, match="does not exist"):
        body_for(str(tmp_path / "missing.npz"))


def test_a_pose_bundles_convert_onto_an_smpl_body(installed: Path) -> None:
    """A video bundle's rotations (IK on the shipped A-pose body, tagged "a-pose") become T-pose-relative on an
    SMPL-built body: the round trip through both conventions is the identity."""
    from diffopt_core.geometry.rotations import axis_angle_to_rotmat

    smpl = load_body(str(installed / "smpl-test.npz"))
    a_rest = load_body().rest_joints().double()
    theta = axis_angle_to_rotmat(0.5 * torch.randn(3, NUM_JOINTS, 3, generator=torch.Generator().manual_seed(1),
                                                   dtype=torch.float64))
    on_a = from_t_pose(theta, t_pose_alignment(a_rest))
    back = smpl.rotations_from(on_a, "a-pose", smpl.rest_joints().double())
    torch.testing.assert_close(back, theta, atol=1e-12, rtol=0)
    assert smpl.rotations_from(theta, SMPL_T_POSE, smpl.rest_joints()) is theta

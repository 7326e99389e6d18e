"""Build a body asset from a user's own SMPL-family model file (SMPL, SMPL+H or SMPL-X; .pkl or .npz).

    diffopt body import-smpl SMPL_NEUTRAL.pkl --name smpl-neutral

SMPL's files cannot ship with this project (their licence forbids redistribution), so the conversion runs on the
user's machine and writes `<body_dir>/<name>.npz` in the format `load_body` reads. SMPL's frame is already the
canonical one (+Y up, facing +Z, left +X) and its first 22 joints are the canonical joints, so the conversion is:
joints from `J_regressor`, the shape space from `shapedirs` (coefficient 1 = one beta), skin weights of the hand,
finger, jaw and eye joints summed onto their nearest canonical ancestor (top 4 kept), COCO face points from five
mesh vertices, and a translation that puts the template's lowest vertex on y = 0 and the pelvis above the origin.
Pose correctives (`posedirs`) are dropped: the project skins with plain linear blend skinning. Rest pose: SMPL's
T-pose, so `smpl_pose_aa` bundles need no conversion on this body.

The official .pkl files are Python 2 pickles holding chumpy and scipy objects; they are read by an unpickler that
only rebuilds NumPy arrays (chumpy's `x` and scipy's CSC arrays), so neither package is needed and no code in the
file can run.
"""

from __future__ import annotations

import codecs
import copyreg
import hashlib
import io
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np

from diffopt_core.body.canonical import NUM_JOINTS, PARENTS
from diffopt_core.body.canonical import BODY_MODEL_NAME, BODY_NAME_PATTERN
from diffopt_core.errors import ConfigError, FormatError
from diffopt_core.jobspec import ZIP_MAGIC

FACE_VERTICES: dict[int, tuple[int, int, int, int, int]] = {
    6890: (332, 2800, 6260, 583, 4071),  # SMPL / SMPL+H: nose, eyes, ears (smplx's vertex_ids)
    10475: (9120, 9448, 9929, 6, 616),  # SMPL-X
}
"""Vertex count -> COCO face vertices (nose, one eye, the other eye, one ear, the other ear); left/right are
told apart by x, so the order within a pair does not matter."""
SMPL_LICENCE = ("SMPL-family model licence of the source file (e.g. https://smpl.is.tue.mpg.de/modellicense); "
                "derived from the user's own model file: do not redistribute")
REQUIRED = ("v_template", "shapedirs", "J_regressor", "weights", "f", "kintree_table")
MAX_DENSE = 50_000_000  # entries of the densified joint regressor (SMPL-X's is 55 x 10475)


class _ChumpyArray:
    """Stands in for chumpy.Ch while unpickling: keeps the array chumpy stores under `x`."""

    def __setstate__(self, state: Any) -> None:
        self.array = np.asarray(state["x"]) if isinstance(state, dict) and "x" in state else None


class _CscMatrix:
    """Stands in for scipy.sparse.csc_matrix while unpickling: rebuilds the dense array."""

    def __setstate__(self, state: dict) -> None:
        shape = tuple(int(n) for n in (state.get("_shape") or state["shape"]))
        indptr, indices, data = state["indptr"], state["indices"], state["data"]
        if len(shape) != 2 or not 0 < shape[0] * shape[1] <= MAX_DENSE or len(indptr) != shape[1] + 1:
            raise ValueError(f"a sparse matrix of shape {shape} with {len(indptr)} column pointers is not a joint "
                             "regressor")
        dense = np.zeros(shape)
        for col in range(shape[1]):
            lo, hi = indptr[col], indptr[col + 1]
            dense[indices[lo:hi], col] = data[lo:hi]
        self.array = dense


def _numpy_core(name: str) -> Any:
    try:
        import numpy._core.multiarray as multiarray
    except ImportError:  # numpy < 2
        import numpy.core.multiarray as multiarray
    return getattr(multiarray, name)


class _ModelUnpickler(pickle.Unpickler):
    """Resolves only NumPy's array reconstruction and the two stand-ins; anything else is refused."""

    def find_class(self, module: str, name: str) -> Any:
        if module.startswith("chumpy"):
            return _ChumpyArray
        if module.startswith("scipy.sparse") and name == "csc_matrix":
            return _CscMatrix
        if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name in ("_reconstruct", "scalar"):
            return _numpy_core(name)
        if module == "numpy" and name in ("ndarray", "dtype"):
            return getattr(np, name)
        if module in ("copy_reg", "copyreg") and name == "_reconstructor":
            return copyreg._reconstructor
        if module in ("__builtin__", "builtins") and name in ("object", "set", "frozenset"):
            return {"object": object, "set": set, "frozenset": frozenset}[name]  # chumpy keeps a set of dirty vars
        if module == "_codecs" and name == "encode":  # how protocols 0-2 written by Python 3 store bytes
            return codecs.encode
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}: a model file holds only arrays")


def _plain(value: Any) -> Any:
    if isinstance(value, _ChumpyArray) and value.array is None:
        return value  # a derived chumpy expression: reported by name below
    return value.array if isinstance(value, (_ChumpyArray, _CscMatrix)) else value


def read_smpl_model(path: str | Path) -> dict[str, Any]:
    """The arrays of an SMPL-family model file (.pkl as distributed, or .npz as smplx converts them), plus
    `sha1` of the file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise FormatError(f"cannot read the model file: {exc.strerror}", path=str(p)) from None
    try:
        if raw.startswith(ZIP_MAGIC):  # an .npz is a ZIP archive
            with np.load(io.BytesIO(raw), allow_pickle=False) as data:  # object members (joint2num...) unread
                model = {k: data[k] for k in REQUIRED if k in data.files}
        else:
            loaded = _ModelUnpickler(io.BytesIO(raw), encoding="latin1").load()
            if not isinstance(loaded, dict):
                raise FormatError(f"expected a dict of arrays, found {type(loaded).__name__}", path=str(p))
            model = {k: _plain(v) for k, v in loaded.items()}
    except (pickle.UnpicklingError, EOFError, ValueError, KeyError, TypeError, IndexError, AttributeError,
            MemoryError) as exc:
        raise FormatError(f"not an SMPL-family model file ({exc})", path=str(p)) from None
    expressions = [k for k in REQUIRED if isinstance(model.get(k), _ChumpyArray)]
    missing = [k for k in REQUIRED if model.get(k) is None]
    if expressions or missing:
        raise FormatError("not an SMPL-family model file: " + "; ".join(
            ([f"missing {', '.join(missing)}"] if missing else [])
            + ([f"{', '.join(expressions)} is a chumpy expression, not stored values"] if expressions else [])),
            path=str(p))
    model["sha1"] = hashlib.sha1(raw).hexdigest()
    return model


def _fold_onto_body_joints(weights: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(V, J) skin weights over all model joints -> (V, 22): each extra joint's weight goes to its nearest
    canonical ancestor (hands and fingers to the wrists, jaw and eyes to the head)."""
    out = weights[:, :NUM_JOINTS].copy()
    for j in range(NUM_JOINTS, weights.shape[1]):
        a = j
        while a >= NUM_JOINTS:
            a = int(parents[a])
        out[:, a] += weights[:, j]
    return out


def _ordered_face_ids(template: np.ndarray, ids: tuple[int, ...]) -> tuple[int, ...]:
    """The five face vertices in COCO order: nose, left eye, right eye, left ear, right ear (left = +x)."""
    nose, e1, e2, a1, a2 = ids
    eyes = (e1, e2) if template[e1, 0] > template[e2, 0] else (e2, e1)
    ears = (a1, a2) if template[a1, 0] > template[a2, 0] else (a2, a1)
    return (nose, *eyes, *ears)


def shape_columns(num_vertices: int, columns: int) -> int:
    """How many of `shapedirs`' columns are body shape: SMPL-X appends expression directions (smplx's rule)."""
    if num_vertices == 10475:
        return 300 if columns >= 400 else 10
    return columns


def smpl_asset(model: dict[str, np.ndarray], name: str, components: int = 10,
               face_vertices: tuple[int, ...] | None = None, source: str = "") -> dict[str, np.ndarray]:
    """The `load_body` arrays of an SMPL-family model (see the module docstring)."""
    v = np.asarray(model["v_template"], dtype=np.float64)
    V = v.shape[0]
    dirs = np.asarray(model["shapedirs"], dtype=np.float64)
    if dirs.ndim != 3 or dirs.shape[:2] != (V, 3):
        raise FormatError(f"shapedirs has shape {dirs.shape}, expected ({V}, 3, S)")
    if components < 1:
        raise ConfigError(f"components must be at least 1, got {components}")
    S = min(components, shape_columns(V, dirs.shape[2]))
    dirs = np.moveaxis(dirs[:, :, :S], 2, 0)  # (S, V, 3)
    J_reg = np.asarray(model["J_regressor"], dtype=np.float64)
    parents = np.asarray(model["kintree_table"])[0].astype(np.int64)
    if J_reg.shape[1] != V or J_reg.shape[0] < NUM_JOINTS:
        raise FormatError(f"J_regressor has shape {J_reg.shape}, expected (>= {NUM_JOINTS}, {V})")
    if tuple(parents[1:NUM_JOINTS]) != PARENTS[1:]:
        raise FormatError("the kinematic tree's first 22 joints are not SMPL's body joints")
    ids = face_vertices or FACE_VERTICES.get(V)
    if ids is None or len(ids) != 5 or max(ids) >= V:
        raise FormatError(f"no COCO face vertices known for a {V}-vertex mesh: pass five vertex ids "
                          "(--face-vertices NOSE EYE EYE EAR EAR)")
    ids = _ordered_face_ids(v, tuple(int(i) for i in ids))

    def points(verts: np.ndarray) -> np.ndarray:  # (..., V, 3) -> (..., V + 22 + 5, 3)
        joints = np.einsum("jv,...vc->...jc", J_reg[:NUM_JOINTS], verts)
        return np.concatenate((verts, joints, verts[..., list(ids), :]), axis=-2)

    mean, basis = points(v), points(dirs)
    lowest = int(np.argmin(v[:, 1]))
    for arr in (mean, basis):  # linear in the betas: floor under the lowest vertex, pelvis above the origin
        shift = np.stack((arr[..., V, 0], arr[..., lowest, 1], arr[..., V, 2]), axis=-1)
        arr -= shift[..., None, :]
    dense = _fold_onto_body_joints(np.asarray(model["weights"], dtype=np.float64), parents)
    top = np.argsort(-dense, axis=1)[:, :4]
    w = np.take_along_axis(dense, top, axis=1)
    w = np.where(w > 1e-4, w, 0.0)
    w /= w.sum(1, keepdims=True)
    return {
        "mean": mean.astype(np.float32), "basis": basis.astype(np.float32), "num_vertices": np.int64(V),
        "faces": np.asarray(model["f"]).astype(np.int32), "skin_joints": top.astype(np.uint8),
        "skin_weights": w.astype(np.float32), "name": np.str_(name), "rest_pose": np.str_("smpl-t-pose"),
        "licence": np.str_(SMPL_LICENCE),
        "source": np.str_(f"{source or 'SMPL-family model'}, {S} shape components, LBS without posedirs"),
    }


def import_smpl(model_path: str | Path, out_path: str | Path, name: str, components: int = 10,
                face_vertices: tuple[int, ...] | None = None) -> dict[str, np.ndarray]:
    """Read `model_path`, convert it, write the asset to `out_path` (atomically); returns the arrays."""
    from diffopt_core.io.atomic import write_bytes_atomic

    if not re.fullmatch(BODY_NAME_PATTERN, name) or name == BODY_MODEL_NAME:
        raise ConfigError(f"body name {name!r} must match {BODY_NAME_PATTERN} and differ from {BODY_MODEL_NAME!r}")
    p = Path(model_path)
    model = read_smpl_model(p)
    arrays = smpl_asset(model, name, components, face_vertices, source=f"{p.name} (sha1 {model['sha1'][:12]})")
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out_path, buffer.getvalue())
    return arrays

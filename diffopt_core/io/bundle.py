"""Track bundle v1 (docs/bundle.md): load, validate, save. NumPy only, so the API can validate uploads
without importing torch.

Units: metres, pixels. Camera: OpenCV pinhole, x_cam = R_cam_from_world @ x_world + t_cam_from_world.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from diffopt_core.body.canonical import NUM_COCO, NUM_JOINTS
from diffopt_core.errors import BundleError
from diffopt_core.geometry.arrays import axis_angle_to_rotmat
from diffopt_core.io.atomic import save_npz_atomic
from diffopt_core.jobspec import HEIGHT_RANGE_M, MAX_FPS

FORMAT_VERSION = 1
FOCAL_RANGE = (0.1, 20.0)  # in units of the image width
ROTATION_TOL = 1e-3
MAX_FRAMES = 100_000
INIT_REST_POSES = ("a-pose", "smpl-t-pose", "body")
PER_FRAME_ITEMS = {"keypoints": NUM_COCO * 3, "init_local_rotmats": NUM_JOINTS * 9, "smpl_pose_aa": 24 * 3,
                   "cam_R": 9, "cam_t": 3, "cam_intrinsics": 4, "init_root_cam": 3, "bbox": 4, "cam_trust": 1}
"""Numbers per frame in each (T, ...) array of docs/bundle.md: a bundle's size is bounded by its frame count."""
SINGLE_KEYS = ("format_version", "fps", "image_size", "body_shape", "height_m", "init_rest_pose", "cam_static",
               "cam_t_metric", "track_id", "source")
"""The arrays of docs/bundle.md that do not grow with T."""
REAL_KINDS = "biuf"
"""NumPy dtype kinds a numeric field may have: bool, integers, floats. Strings ("30") and complex numbers would
cast to float silently (a complex one losing its imaginary part), so they are problems, not conversions."""


@dataclass
class TrackBundle:
    """One person's track in one video; arrays are float64 and T frames long."""

    fps: float
    image_size: tuple[int, int]
    keypoints: np.ndarray  # (T, 17, 3) x, y, confidence
    init_local_rotmats: np.ndarray  # (T, 22, 3, 3); [:, 0] = R_cam_from_pelvis
    cam_R: np.ndarray  # (T, 3, 3) R_cam_from_world
    cam_t: np.ndarray  # (T, 3)
    cam_intrinsics: np.ndarray  # (T, 4) fx, fy, cx, cy
    body_shape: np.ndarray | None = None
    height_m: float | None = None
    init_root_cam: np.ndarray | None = None
    init_rest_pose: str = "a-pose"
    """What `init_local_rotmats` are relative to: "a-pose" (the shipped body's rest pose; what an untagged bundle
    means), "smpl-t-pose" (SMPL's) or "body" (the rest pose of whichever body the fit uses)."""
    bbox: np.ndarray | None = None
    cam_trust: np.ndarray | None = None
    """(T,) how far the camera *translation* of each frame can be trusted, 0..1 (1 where absent: a SLAM camera).
    The fit takes the camera's translation from the person where it is low (docs/bundle.md)."""
    cam_static: bool = False
    """The camera did not translate (a tripod, perhaps panning a little): the fit keeps every camera centre where
    the input put it and refines only rotation and focal length."""
    cam_t_metric: bool = False
    """`cam_t` is in metres (the front-end measured its scale from the floor, `video.ground`): the fit takes it
    as it is instead of estimating a monocular-SLAM scale."""
    source: str = ""
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.keypoints.shape[0])

    def to_arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {
            "format_version": np.int64(FORMAT_VERSION),
            "fps": np.float64(self.fps),
            "image_size": np.asarray(self.image_size, dtype=np.int64),
            "keypoints": self.keypoints, "init_local_rotmats": self.init_local_rotmats,
            "cam_R": self.cam_R, "cam_t": self.cam_t, "cam_intrinsics": self.cam_intrinsics,
            "source": np.str_(self.source),
        }
        for key in ("body_shape", "init_root_cam", "bbox", "cam_trust"):
            if getattr(self, key) is not None:
                out[key] = np.asarray(getattr(self, key))
        if self.height_m is not None:
            out["height_m"] = np.float64(self.height_m)
        out["init_rest_pose"] = np.str_(self.init_rest_pose)
        for flag in ("cam_static", "cam_t_metric"):
            if getattr(self, flag):
                out[flag] = np.bool_(True)
        return out


def _shape_problem(name: str, arr: np.ndarray, expected: tuple) -> str | None:
    if arr.ndim != len(expected) or any(e is not None and a != e for a, e in zip(arr.shape, expected)):
        want = "(" + ", ".join("T" if e is None else str(e) for e in expected) + ")"
        return f"'{name}' has shape {tuple(arr.shape)}, expected {want}"
    return None


def _as_float(name: str, arrays: Mapping[str, np.ndarray], problems: list[str]) -> np.ndarray | None:
    a = np.asarray(arrays[name])
    if a.dtype.kind not in REAL_KINDS:
        problems.append(f"'{name}' has dtype {a.dtype}, expected real numbers")
        return None
    return a.astype(np.float64)


def _check_rotations(name: str, R: np.ndarray, problems: list[str]) -> None:
    flat = R.reshape(-1, 3, 3)
    err = np.abs(flat.transpose(0, 2, 1) @ flat - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(flat)
    bad = np.nonzero((err > ROTATION_TOL) | (det < 0))[0]
    if bad.size:
        problems.append(f"'{name}' holds {bad.size} matrices that are not rotations "
                        f"(|R^T R - I| <= {ROTATION_TOL} and det = +1 required; first at flat index {bad[0]})")


def _check_scalars(arrays: Mapping[str, np.ndarray], problems: list[str]) -> tuple[float, tuple[int, int]]:
    fps, size = float("nan"), (0, 0)
    raw_fps, raw_size = np.asarray(arrays["fps"]), np.asarray(arrays["image_size"])
    try:
        if raw_fps.dtype.kind not in REAL_KINDS:
            raise TypeError
        fps = float(raw_fps.reshape(()))
        if not np.isfinite(fps) or fps <= 0 or fps > MAX_FPS:
            problems.append(f"'fps' is {fps}, expected 0 < fps <= {MAX_FPS:g}")
    except (TypeError, ValueError):
        problems.append(f"'fps' must be a single number, got dtype {raw_fps.dtype} shape {raw_fps.shape}")
    try:
        if raw_size.dtype.kind not in REAL_KINDS:
            raise TypeError
        s = raw_size.astype(np.int64).reshape(-1)
        if s.shape != (2,) or (s <= 0).any() or (s > 20000).any():
            problems.append(f"'image_size' is {s.tolist()}, expected [width, height] in 1..20000 pixels")
        else:
            size = (int(s[0]), int(s[1]))
    except (TypeError, ValueError):
        problems.append(f"'image_size' must be two integers [width, height], got dtype {raw_size.dtype}")
    if "format_version" in arrays:
        version = _scalar("format_version", arrays, int, "an integer", problems)
        if version is not None and version != FORMAT_VERSION:
            problems.append(f"'format_version' is {version}, this reader reads {FORMAT_VERSION}")
    return fps, size


def _scalar(name: str, arrays: Mapping[str, np.ndarray], kind: type, what: str,
            problems: list[str]) -> int | float | str | None:
    """`arrays[name]` as one `kind` value (int, float or str), or None after noting the problem."""
    a = np.asarray(arrays[name])
    if a.shape != ():
        problems.append(f"'{name}' has shape {a.shape}, expected () (a single value: {what})")
        return None
    if kind is str:
        if a.dtype.kind != "U":
            problems.append(f"'{name}' has dtype {a.dtype}, expected a string")
            return None
        return str(a)
    if a.dtype.kind not in ("biu" if kind is int else "biuf"):
        problems.append(f"'{name}' has dtype {a.dtype}, expected {what}")
        return None
    return kind(a)


def _init_rotations(arrays: Mapping[str, np.ndarray], problems: list[str]) -> np.ndarray | None:
    if "init_local_rotmats" in arrays:
        R = _as_float("init_local_rotmats", arrays, problems)
        if R is None:
            return None
        p = _shape_problem("init_local_rotmats", R, (None, NUM_JOINTS, 3, 3))
        if p:
            problems.append(p)
            return None
        return R
    if "smpl_pose_aa" in arrays:
        aa = _as_float("smpl_pose_aa", arrays, problems)
        if aa is None:
            return None
        p = _shape_problem("smpl_pose_aa", aa, (None, 24, 3))
        if p:
            problems.append(p)
            return None
        return axis_angle_to_rotmat(aa[:, :NUM_JOINTS])  # still T-pose-relative: init_rest_pose says so
    problems.append("missing initial pose: need 'init_local_rotmats' (T, 22, 3, 3) or 'smpl_pose_aa' (T, 24, 3)")
    return None


def validate_bundle_arrays(arrays: Mapping[str, np.ndarray], source: str = "bundle") -> TrackBundle:
    """Check every field of docs/bundle.md; raise one BundleError that lists every problem found."""
    problems: list[str] = []
    required = ("fps", "image_size", "keypoints", "cam_R", "cam_t", "cam_intrinsics")
    missing = [k for k in required if k not in arrays]
    problems += [f"missing key '{k}'" for k in missing]
    fps, size = _check_scalars(arrays, problems) if not {"fps", "image_size"} & set(missing) else (0.0, (0, 0))
    specs = {"keypoints": (None, NUM_COCO, 3), "cam_R": (None, 3, 3), "cam_t": (None, 3), "cam_intrinsics": (None, 4)}
    arr: dict[str, np.ndarray] = {}
    for name, spec in specs.items():
        if name in missing:
            continue
        a = _as_float(name, arrays, problems)
        if a is not None:
            p = _shape_problem(name, a, spec)
            problems.append(p) if p else arr.__setitem__(name, a)
    R_init = _init_rotations(arrays, problems)
    if R_init is not None:
        arr["init_local_rotmats"] = R_init
    lengths = {k: v.shape[0] for k, v in arr.items()}
    if len(set(lengths.values())) > 1:
        problems.append("frame counts disagree: " + ", ".join(f"{k} has {n}" for k, n in lengths.items()))
    T = min(lengths.values()) if lengths else 0
    if lengths and T < 2:
        problems.append(f"the bundle has {T} frame(s), at least 2 are needed")
    if T > MAX_FRAMES:
        problems.append(f"the bundle has {T} frames, at most {MAX_FRAMES} are supported")
    _check_values(arr, size, problems)
    optional = _optional_fields(arrays, T, problems)
    if problems:
        raise BundleError(problems, source=source)
    return TrackBundle(fps=fps, image_size=size, source=str(arrays.get("source", "")), **arr, **optional)


def _check_values(arr: dict[str, np.ndarray], size: tuple[int, int], problems: list[str]) -> None:
    if "keypoints" in arr:
        kp = arr["keypoints"]
        conf = kp[..., 2]
        if not np.isfinite(conf).all() or (conf < 0).any() or (conf > 1).any():
            problems.append("keypoint confidences must be finite and in [0, 1]")
        else:
            detected = conf > 0
            if not np.isfinite(kp[..., :2][detected]).all():
                problems.append("'keypoints' has NaN/Inf coordinates on detected keypoints (confidence > 0)")
            if (detected.sum(axis=1) > 0).sum() < 2:
                problems.append("fewer than 2 frames have any detected keypoint")
            kp[..., :2][~detected] = 0.0
    for name in ("cam_R", "cam_t", "cam_intrinsics", "init_local_rotmats"):
        if name in arr and not np.isfinite(arr[name]).all():
            problems.append(f"'{name}' contains NaN or Inf")
        elif name in ("cam_R", "init_local_rotmats") and name in arr:
            _check_rotations(name, arr[name], problems)
    if "cam_intrinsics" in arr and np.isfinite(arr["cam_intrinsics"]).all() and size[0] > 0:
        f = arr["cam_intrinsics"][:, :2] / size[0]
        lo, hi = FOCAL_RANGE
        if (f < lo).any() or (f > hi).any():
            problems.append(f"focal lengths range over [{f.min() * size[0]:.1f}, {f.max() * size[0]:.1f}] px, "
                            f"expected within [{lo:g}, {hi:g}] x image width = [{lo * size[0]:.0f}, {hi * size[0]:.0f}] px")


def _optional_fields(arrays: Mapping[str, np.ndarray], T: int, problems: list[str]) -> dict:
    out: dict = {}
    if "smpl_pose_aa" in arrays and "init_local_rotmats" not in arrays:
        out["init_rest_pose"] = "smpl-t-pose"
    if "init_rest_pose" in arrays:
        rest = _scalar("init_rest_pose", arrays, str, "a string", problems)
        if rest is not None and rest not in INIT_REST_POSES:
            problems.append(f"'init_rest_pose' is {rest!r}, expected one of {', '.join(INIT_REST_POSES)}")
        out["init_rest_pose"] = rest
    if "body_shape" in arrays:
        s = _as_float("body_shape", arrays, problems)
        if s is not None and (s.ndim != 1 or not np.isfinite(s).all() or s.shape[0] > 64):
            problems.append(f"'body_shape' must be a finite vector of at most 64 coefficients, got shape {s.shape}")
        out["body_shape"] = s
    if "height_m" in arrays:
        h = _scalar("height_m", arrays, float, "a number in metres", problems)
        if h is not None and not HEIGHT_RANGE_M[0] <= h <= HEIGHT_RANGE_M[1]:
            problems.append(f"'height_m' is {h}, expected {HEIGHT_RANGE_M[0]:g}..{HEIGHT_RANGE_M[1]:g} m")
        out["height_m"] = h
    if "cam_trust" in arrays:
        w = _as_float("cam_trust", arrays, problems)
        if w is not None and (w.shape != (T,) or not np.isfinite(w).all() or (w < 0).any() or (w > 1).any()):
            problems.append(f"'cam_trust' must be (T,) = ({T},) values in [0, 1], got shape {w.shape}")
        out["cam_trust"] = w
    for name in ("cam_static", "cam_t_metric"):
        if name in arrays:
            flag = np.asarray(arrays[name])
            if flag.shape != () or flag.dtype.kind not in "biu":
                problems.append(f"'{name}' must be a single boolean, got dtype {flag.dtype} shape {flag.shape}")
            else:
                out[name] = bool(flag)
    for name, spec in (("init_root_cam", (T, 3)), ("bbox", (T, 4))):
        if name in arrays:
            a = _as_float(name, arrays, problems)
            if a is not None:
                p = _shape_problem(name, a, spec)
                if p:
                    problems.append(p)
                elif not np.isfinite(a).all():
                    problems.append(f"'{name}' contains NaN or Inf")
                out[name] = a
    return out


def load_bundle(path: str | Path) -> TrackBundle:
    """Read and validate a bundle file; raises BundleError naming every problem."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise BundleError([f"no such file: {p}"], source=p.name) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise BundleError([f"not a readable .npz archive ({exc.__class__.__name__}: {exc})"], source=p.name) from None
    return validate_bundle_arrays(arrays, source=p.name)


def save_bundle(bundle: TrackBundle, path: str | Path) -> None:
    """Write atomically (temporary file, then rename)."""
    save_npz_atomic(path, bundle.to_arrays())

"""Rendered ground truth: a held-out mocap segment on the canonical body, filmed in headless Blender to an MP4.

The truth is the synthetic benchmark's (`ground_truth.build_ground_truth`: the body's shape fitted to the clip,
IK rotations, FK joints); the camera is the scenario generator's operator (`camera_path.operator_camera`) in one
of `CAMERA_PRESETS`, or a tripod. The motion is written as the project's own GLB (`io/glb.py`: the skinned body in
the subject's shape) and imported into Blender by `io/blender_import.py`; `render_scene.py` adds a textured floor,
a textured wall around the scene (numpy noise, tiles and blobs, written as PNGs here: nothing is downloaded), the
camera keyed on every frame, and renders with Workbench. Frames -> MP4 by `video.encode.write_mp4`.
World: the core's (+Y up, metres); camera: OpenCV pinhole, `x_cam = R_cam_from_world @ x_world + t`. The focal
length is the front-end's default (60 degrees across the longer side, `video.track.default_intrinsics`), so
`diffopt run` uses the true intrinsics without being told them.
Cache: one folder per (clip, segment, camera preset, seed): video.mp4, truth.npz, render.json (config, the MP4's
SHA-256, the render rate); a folder whose render.json matches the request is reused.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import subprocess
import tempfile
import time
import zlib
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import zoom
from scipy.spatial.transform import Rotation

from diffopt_core import __version__
from diffopt_core.body.model import CanonicalBody, load_body
from diffopt_core.errors import ConfigError, ToolError
from diffopt_core.eval.alignment import heading_from_rotmats, yaw_matrix
from diffopt_core.eval.camera_path import UP, look_at, operator_camera
from diffopt_core.eval.clips import Segment
from diffopt_core.eval.ground_truth import GroundTruth, build_ground_truth
from diffopt_core.eval.scenario import TrueCamera, stream
from diffopt_core.eval.scenario_config import CameraConfig
from diffopt_core.io.motion import MotionData

SCENE_SCRIPT = Path(__file__).with_name("render_scene.py")
BLENDER_IMPORT_DIR = Path(__file__).resolve().parents[1] / "io"
MARK = "DIFFOPT_RENDER "
CV_FROM_BLENDER_CAMERA = np.diag([1.0, -1.0, -1.0])
"""Blender camera axes (x right, y up, looks down -z) in OpenCV camera axes (x right, y down, z forward)."""
BLENDER_FROM_CORE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""The glTF importer's axis change: core/glTF (+Y up) -> Blender (+Z up)."""


@dataclass(frozen=True)
class RenderConfig:
    """How a rendered benchmark video is made (everything but the clip, the camera preset and the seed)."""

    image_size: tuple[int, int] = (640, 360)
    """Width and height in pixels."""
    fov_deg: float = 60.0
    """Horizontal field of view; 60 is the front-end's default, so the true intrinsics need not be passed."""
    fps: float = 30.0
    """Frame rate of the video (the clip is resampled to it)."""
    render_aa: str = "OFF"
    """Workbench anti-aliasing samples ('OFF', '5', '8', ...): 'OFF' renders 1.8x faster than '8' here."""
    shadows: bool = False
    """Workbench shadows (the subject's shadow on the floor); off: 1.4x faster on this machine's software GL."""
    floor_size_m: float = 60.0
    """Side of the floor plane."""
    floor_tile_m: float = 4.0
    """Floor covered by one copy of the floor texture."""
    wall_radius_m: float = 14.0
    """Radius of the textured cylinder around the scene."""
    wall_height_m: float = 12.0
    """Height of that cylinder."""
    wall_repeat: float = 8.0
    """Copies of the wall texture around the cylinder."""
    texture_px: int = 1024
    """Side of the generated textures."""
    subject_rgb: tuple[float, float, float] = (0.72, 0.52, 0.42)
    """The body's colour (a skin tone; Workbench shades it with the studio light)."""
    timeout_s: float = 1800.0
    """Longest one Blender render may take."""


def _camera(distance_m: float = 3.5, **kw: float) -> CameraConfig:
    return CameraConfig(image_size=(640, 360), focal_px=0.0, distance_m=distance_m, **kw)


CAMERA_PRESETS: dict[str, CameraConfig] = {
    "static": _camera(5.0, shake_pos_m=0.0, shake_rot_deg=0.0, bob_m=0.0, azimuth_deg=60.0),
    "pan": _camera(4.5, follow_lag_s=1e9, aim_lag_s=0.2, shake_pos_m=0.0, shake_rot_deg=0.15, bob_m=0.0,
                   azimuth_deg=45.0),
    "follow": _camera(),
    "handheld": _camera(2.5, follow_lag_s=0.4, aim_lag_s=0.15, shake_pos_m=0.03, shake_rot_deg=1.5, bob_m=0.03),
}
"""Camera presets. `static`: a tripod that sees the whole path (placed `azimuth_deg` off the direction of travel,
aimed at the middle of the path, moved back until the path fits the frame). `pan`: a tripod head that turns to
follow the pelvis. `follow`: the `emdb-like` operator (walks after the person with a lag, hand shake, bob).
`handheld`: the `hard` operator (close, strong shake). focal_px is set from RenderConfig.fov_deg."""


def focal_px(cfg: RenderConfig) -> float:
    """fx = fy of the render: the front-end's default-FOV formula (`video.track.default_intrinsics`)."""
    return 0.5 * max(cfg.image_size) / np.tan(np.radians(cfg.fov_deg) / 2.0)


def tripod_camera(pelvis: np.ndarray, heading0: float, cam: CameraConfig, hfov_rad: float,
                  aspect: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fixed camera that keeps the whole (T, 3) pelvis path in view: (R_cam_from_world, t, centres)."""
    ground = pelvis * np.array([1.0, 0.0, 1.0])
    travel = ground[-1] - ground[0]
    if np.linalg.norm(travel) < 0.5:  # standing: look at the front as the operator does
        travel = np.array([np.sin(heading0), 0.0, np.cos(heading0)])
    travel /= np.linalg.norm(travel)
    mid = 0.5 * (ground.min(0) + ground.max(0))
    side = yaw_matrix(np.deg2rad(cam.azimuth_deg)) @ travel
    extent = float(np.linalg.norm(ground - mid, axis=-1).max())
    vfov = 2 * np.arctan(np.tan(hfov_rad / 2) / aspect)
    distance = max(cam.distance_m, 1.6 * extent / np.tan(hfov_rad / 2), 1.3 / np.tan(vfov / 2))
    centre = mid + side * distance + UP * cam.height_m
    aim = mid + UP * float(np.median(pelvis[:, 1]))
    T = pelvis.shape[0]
    R = np.repeat(look_at(centre[None], aim[None]), T, axis=0)
    centres = np.repeat(centre[None], T, axis=0)
    return R, -np.einsum("tij,tj->ti", R, centres), centres


def true_camera(truth: GroundTruth, preset: str, cfg: RenderConfig, seed: int) -> TrueCamera:
    """The camera that films the truth: the operator of `preset`, its shake drawn from the scenario's stream."""
    if preset not in CAMERA_PRESETS:
        raise ConfigError(f"unknown camera preset {preset!r}; choose one of {', '.join(CAMERA_PRESETS)}")
    f = focal_px(cfg)
    cam = replace(CAMERA_PRESETS[preset], image_size=cfg.image_size, focal_px=f)
    heading0 = float(heading_from_rotmats(truth.global_rotmats[:1, 0])[0])
    pelvis = truth.joints_world[:, 0]
    W, H = cfg.image_size
    if preset == "static":
        R, t, centres = tripod_camera(pelvis, heading0, cam, 2 * np.arctan(W / (2 * f)), W / H)
    else:
        R, t, centres = operator_camera(pelvis, heading0, cfg.fps, cam, stream(seed, truth.clip, truth.start,
                                                                               "camera"))
    K = np.tile([f, f, W / 2.0, H / 2.0], (truth.num_frames, 1))
    return TrueCamera(R=R, t=t, centres=centres, intrinsics=K, slam_scale=1.0)


def truth_motion(truth: GroundTruth, camera: TrueCamera, cfg: RenderConfig, body: CanonicalBody) -> MotionData:
    """The truth as a MotionData (for the GLB the renderer imports, and for scoring the truth against itself)."""
    return MotionData(fps=cfg.fps, local_rotmats=truth.local_rotmats, root_trans=truth.root_trans,
                      rest_joints=truth.rest_joints, joints_world=truth.joints_world, cam_R=camera.R, cam_t=camera.t,
                      cam_intrinsics=camera.intrinsics, image_size=np.array(cfg.image_size),
                      body_model=body.name, body_shape=truth.body_shape, prior_used=False,
                      config_json=json.dumps({"render_truth": truth.clip}), software_version=__version__)


def blender_camera_keys(camera: TrueCamera) -> tuple[list[list[float]], list[list[float]]]:
    """Per-frame Blender camera object location and w, x, y, z quaternion (Blender's +Z-up world)."""
    R_world_from_bcam = np.einsum("tji,jk->tik", camera.R, CV_FROM_BLENDER_CAMERA)  # R_cv^T @ diag(1,-1,-1)
    R_b = np.einsum("ij,tjk->tik", BLENDER_FROM_CORE, R_world_from_bcam)
    q = Rotation.from_matrix(R_b).as_quat()  # x, y, z, w
    for i in range(1, q.shape[0]):  # sign-continuous, so linear interpolation between keys stays short
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    loc = camera.centres @ BLENDER_FROM_CORE.T
    return loc.tolist(), q[:, [3, 0, 1, 2]].tolist()


# --- textures -------------------------------------------------------------------------------------------------

def write_png(path: Path, rgb: np.ndarray) -> None:
    """An 8-bit RGB PNG (zlib only; deterministic bytes)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + row.tobytes() for row in np.ascontiguousarray(rgb, dtype=np.uint8))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def multiscale_noise(rng: np.random.Generator, n: int, octaves: tuple[int, ...] = (4, 8, 16, 32, 64, 128)) -> np.ndarray:
    """(n, n) value noise in [0, 1]: bilinear upsampling of random grids, finer octaves weaker (1/f-like)."""
    out = np.zeros((n, n))
    total = 0.0
    for i, cells in enumerate(octaves):
        amp = 0.65 ** i
        out += amp * zoom(rng.random((cells, cells)), n / cells, order=1)[:n, :n]
        total += amp
    out /= total
    return (out - out.min()) / max(out.max() - out.min(), 1e-9)


def floor_texture(rng: np.random.Generator, n: int) -> np.ndarray:
    """Stone tiles (random tones, dark grout) over multi-scale noise: corners at every scale for KLT."""
    tiles = 8
    tone = zoom(rng.uniform(0.45, 0.85, (tiles, tiles)), n / tiles, order=0)[:n, :n]
    noise = multiscale_noise(rng, n)
    grey = 0.55 * tone + 0.45 * noise
    yy, xx = np.mgrid[0:n, 0:n]
    grout = ((yy % (n // tiles)) < n // 128) | ((xx % (n // tiles)) < n // 128)
    grey = np.where(grout, 0.2, grey)
    tint = np.array([0.95, 0.88, 0.78])
    return np.clip(grey[..., None] * tint * 255, 0, 255).astype(np.uint8)


def wall_texture(rng: np.random.Generator, n: int, blobs: int = 160) -> np.ndarray:
    """Coloured blobs of many sizes on a noisy backdrop (a busy, non-repeating background)."""
    base = multiscale_noise(rng, n)[..., None] * np.array([0.5, 0.55, 0.6]) + 0.2
    img = base.copy()
    yy, xx = np.mgrid[0:n, 0:n]
    for _ in range(blobs):
        cy, cx = rng.uniform(0, n, 2)
        r = n * rng.uniform(0.01, 0.07)
        ar = rng.uniform(0.4, 2.5)
        mask = ((yy - cy) / r) ** 2 + ((xx - cx) / (r * ar)) ** 2 < 1.0
        img[mask] = rng.uniform(0.05, 0.95, 3)
    return np.clip(img * 255, 0, 255).astype(np.uint8)


# --- the render -----------------------------------------------------------------------------------------------

@dataclass
class RenderedClip:
    """A rendered benchmark video and its truth."""

    folder: Path
    video: Path
    truth: GroundTruth
    camera: TrueCamera
    meta: dict

    @property
    def sha256(self) -> str:
        return str(self.meta["video_sha256"])


def cache_key(segment: Segment, preset: str, seed: int, cfg: RenderConfig) -> str:
    """Folder name: clip stem, segment, preset, seed and a hash of the render settings."""
    stem = Path(segment.clip.name).name.split(".")[0]
    h = hashlib.sha1(json.dumps([segment.clip.name, asdict(cfg)], sort_keys=True).encode()).hexdigest()[:8]
    return f"{stem}@{segment.start}+{segment.length}_{preset}_{seed}_{h}"


def request(segment: Segment, preset: str, seed: int, cfg: RenderConfig) -> dict:
    """What a cached render must have been made from to be reused."""
    return {"clip": segment.clip.name, "start": segment.start, "length": segment.length, "preset": preset,
            "seed": int(seed), "config": asdict(cfg), "camera": asdict(CAMERA_PRESETS[preset])}


def load_cached(folder: Path, want: dict, body: CanonicalBody) -> RenderedClip | None:
    """The cached render in `folder` if it was made from `want` and its video is intact."""
    meta_path, video = folder / "render.json", folder / "video.mp4"
    if not (meta_path.is_file() and video.is_file()):
        return None
    meta = json.loads(meta_path.read_text())
    if meta.get("request") != json.loads(json.dumps(want)) or sha256_file(video) != meta.get("video_sha256"):
        return None
    return RenderedClip(folder, video, *load_truth(folder / "truth.npz"), meta)


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save_truth(path: Path, truth: GroundTruth, camera: TrueCamera, extra: dict) -> None:
    np.savez(path, clip=truth.clip, start=truth.start, fps=truth.fps, body_shape=truth.body_shape,
             rest_joints=truth.rest_joints, local_rotmats=truth.local_rotmats, root_trans=truth.root_trans,
             joints_world=truth.joints_world, global_rotmats=truth.global_rotmats,
             bone_residual_mm=truth.bone_residual_mm, fk_residual_mm=truth.fk_residual_mm,
             cam_R=camera.R, cam_t=camera.t, cam_centres=camera.centres, cam_intrinsics=camera.intrinsics,
             config_json=json.dumps(extra))


def load_truth(path: Path) -> tuple[GroundTruth, TrueCamera]:
    with np.load(path) as z:
        truth = GroundTruth(clip=str(z["clip"]), start=int(z["start"]), fps=float(z["fps"]),
                            body_shape=z["body_shape"], rest_joints=z["rest_joints"],
                            local_rotmats=z["local_rotmats"], root_trans=z["root_trans"],
                            joints_world=z["joints_world"], global_rotmats=z["global_rotmats"],
                            bone_residual_mm=float(z["bone_residual_mm"]), fk_residual_mm=float(z["fk_residual_mm"]))
        camera = TrueCamera(R=z["cam_R"], t=z["cam_t"], centres=z["cam_centres"], intrinsics=z["cam_intrinsics"],
                            slam_scale=1.0)
    return truth, camera


def scene_spec(tmp: Path, glb: Path, camera: TrueCamera, truth: GroundTruth, cfg: RenderConfig,
               rng: np.random.Generator) -> dict:
    """The JSON `render_scene.py` reads; writes the textures into `tmp`."""
    write_png(tmp / "floor.png", floor_texture(rng, cfg.texture_px))
    write_png(tmp / "wall.png", wall_texture(rng, cfg.texture_px))
    loc, quat = blender_camera_keys(camera)
    mid = 0.5 * (truth.joints_world[:, 0].min(0) + truth.joints_world[:, 0].max(0))
    centre = BLENDER_FROM_CORE @ (mid * np.array([1.0, 0.0, 1.0]))
    W, _ = cfg.image_size
    return {"glb": str(glb), "blender_import_dir": str(BLENDER_IMPORT_DIR), "frames_dir": str(tmp / "frames"),
            "floor_texture": str(tmp / "floor.png"), "wall_texture": str(tmp / "wall.png"),
            "floor_size_m": cfg.floor_size_m, "floor_tile_m": cfg.floor_tile_m, "wall_radius_m": cfg.wall_radius_m,
            "wall_height_m": cfg.wall_height_m, "wall_repeat": cfg.wall_repeat, "centre_xy": centre[:2].tolist(),
            "subject_rgb": list(cfg.subject_rgb), "resolution": list(cfg.image_size), "render_aa": cfg.render_aa, "shadows": cfg.shadows,
            "lens_mm": float(camera.intrinsics[0, 0] * 36.0 / W), "shift": [0.0, 0.0],
            "cam_location": loc, "cam_quat_wxyz": quat}


def run_scene(blender: str, spec_path: Path, timeout_s: float) -> dict:
    """Run render_scene.py in Blender; its summary line, or ToolError with the end of Blender's output."""
    cmd = [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(SCENE_SCRIPT), "--",
           str(spec_path)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        raise ToolError(blender, f"render did not finish within {timeout_s:g} s") from None
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith(MARK)), None)
    if proc.returncode != 0 or line is None:
        raise ToolError(blender, f"exit status {proc.returncode}: {(proc.stdout[-1500:] + proc.stderr[-1500:]).strip()}")
    return json.loads(line[len(MARK):])


def render_segment(segment: Segment, preset: str, seed: int, cache_root: Path, cfg: RenderConfig = RenderConfig(),
                   body: CanonicalBody | None = None, blender: str = "blender") -> RenderedClip:
    """Render (or reuse) the video of `segment` filmed by camera `preset`; the truth beside it."""
    from diffopt_core.io.fbx import find_blender
    from diffopt_core.io.glb import GlbConfig, body_mesh_for, export_glb
    from diffopt_core.video.encode import write_mp4

    body = body or load_body()
    folder = Path(cache_root) / cache_key(segment, preset, seed, cfg)
    want = request(segment, preset, seed, cfg)
    cached = load_cached(folder, want, body)
    if cached is not None:
        return cached
    exe = find_blender(blender)
    t0 = time.perf_counter()
    truth = build_ground_truth(segment.clip, cfg.fps, segment.start, segment.length, body)
    camera = true_camera(truth, preset, cfg, seed)
    motion = truth_motion(truth, camera, cfg, body)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="diffopt-render-") as tmp_s:
        tmp = Path(tmp_s)
        glb = tmp / "truth.glb"
        export_glb(motion, glb, body_mesh_for(motion, body), GlbConfig(include_camera=False, include_ground=False))
        # The textures draw from the scenario's "shape" stream: a render draws no shape noise, and a stream of
        # its own would change every cached video's bytes.
        spec = scene_spec(tmp, glb, camera, truth, cfg, stream(seed, truth.clip, truth.start, "shape"))
        (tmp / "scene.json").write_text(json.dumps(spec))
        out = run_scene(exe, tmp / "scene.json", cfg.timeout_s)
        frames = sorted((tmp / "frames").glob("f_*.png"))
        if len(frames) != truth.num_frames:
            raise ToolError(blender, f"rendered {len(frames)} frames, expected {truth.num_frames}")
        write_mp4(frames, folder / "video.mp4", cfg.fps)
    wall = time.perf_counter() - t0
    meta = {"request": want, "video_sha256": sha256_file(folder / "video.mp4"), "frames": truth.num_frames,
            "render_s": out["render_s"], "render_fps": truth.num_frames / max(out["render_s"], 1e-9),
            "wall_s": wall, "blender": out["import"].get("blender"), "fx": float(camera.intrinsics[0, 0]),
            "software_version": __version__}
    save_truth(folder / "truth.npz", truth, camera, {k: v for k, v in meta.items() if k != "request"})
    (folder / "render.json").write_text(json.dumps(meta, indent=1))
    return RenderedClip(folder, folder / "video.mp4", truth, camera, meta)


def remove_cached(folder: Path) -> None:
    """Delete one cached render (e.g. before re-rendering it)."""
    shutil.rmtree(folder, ignore_errors=True)

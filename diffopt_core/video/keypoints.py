"""2D and 3D body landmarks with MediaPipe Pose (legacy `mp.solutions.pose`, models shipped in the wheel).

MediaPipe gives 33 landmarks per frame: image landmarks normalised to [0, 1] (converted here to full-resolution
pixels, x right, y down) with a visibility in [0, 1], and metric "world" landmarks in metres with the origin at
the hip centre and axes aligned with the camera (x right, y down, z away from the camera, as OpenCV's camera
frame). One person is tracked: MediaPipe follows the person it detected; a detection whose box does not overlap
the last accepted box (within `identity_gap_s`) is taken for somebody else and rejected. Frames without an
accepted person have zero confidence and NaN landmarks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from diffopt_core.errors import VideoError

NUM_LANDMARKS = 33
MP_INDEX = {name: i for i, name in enumerate((
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_foot_index", "right_foot_index",
))}
COCO17_FROM_MP = np.array([0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28])
"""COCO-17 keypoint k is MediaPipe landmark COCO17_FROM_MP[k] (same subject-left/right convention)."""


@dataclass(frozen=True)
class PoseConfig:
    """MediaPipe Pose settings and the single-person identity gate."""

    model_complexity: int = 1
    """0 = lite, 1 = full (both ship in mediapipe 0.10.14); 2 = heavy is not shipped and needs a download."""
    min_detection_confidence: float = 0.5
    """Person detector threshold."""
    min_tracking_confidence: float = 0.5
    """Below this the landmark tracker gives up and the detector runs again."""
    smooth_landmarks: bool = True
    """MediaPipe's temporal landmark filter."""
    identity_iou: float = 0.05
    """A new box overlapping the last accepted one less than this is taken for another person."""
    identity_gap_s: float = 0.5
    """After this long without an accepted person, any person is accepted again."""


@dataclass
class LandmarkTrack:
    """Per-frame landmarks of one person; T frames."""

    image: np.ndarray
    """(T, 33, 3) x, y in full-resolution pixels and visibility in [0, 1]; NaN x, y and 0 where absent."""
    world: np.ndarray
    """(T, 33, 3) metres, camera-aligned axes (x right, y down, z forward), origin at the hip centre; NaN where absent."""
    present: np.ndarray
    """(T,) bool: a person was accepted in this frame."""

    @property
    def num_frames(self) -> int:
        return int(self.present.shape[0])


def _import_mediapipe():
    try:
        import mediapipe as mp  # noqa: PLC0415 (optional dependency)
    except ImportError as exc:
        raise VideoError("the video front-end needs MediaPipe: pip install 'diffopt[video]' "
                         f"(mediapipe==0.10.14); import failed: {exc}") from None
    if not hasattr(mp, "solutions"):
        raise VideoError(f"mediapipe {getattr(mp, '__version__', '?')} has no legacy `solutions.pose` API; "
                         "install mediapipe==0.10.14")
    return mp


def landmark_bbox(image_landmarks: np.ndarray, min_visibility: float = 0.3) -> np.ndarray | None:
    """(33, 3) -> box (x0, y0, x1, y1) in pixels around the landmarks seen with some visibility."""
    lm = image_landmarks
    ok = np.isfinite(lm[:, 0]) & (lm[:, 2] >= min_visibility)
    if ok.sum() < 3:
        return None
    xs, ys = lm[ok, 0], lm[ok, 1]
    return np.array([xs.min(), ys.min(), xs.max(), ys.max()])


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (x0, y0, x1, y1) boxes."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


class PoseEstimator:
    """Stateful per-frame MediaPipe Pose with the identity gate; call `process` on consecutive frames."""

    def __init__(self, config: PoseConfig, image_size: tuple[int, int], fps: float) -> None:
        if config.model_complexity not in (0, 1):
            raise VideoError(f"model_complexity {config.model_complexity} is not shipped offline; use 0 or 1")
        mp = _import_mediapipe()
        self._pose = mp.solutions.pose.Pose(
            static_image_mode=False, model_complexity=config.model_complexity,
            smooth_landmarks=config.smooth_landmarks, enable_segmentation=False,
            min_detection_confidence=config.min_detection_confidence,
            min_tracking_confidence=config.min_tracking_confidence)
        self.config, self.image_size, self.fps = config, image_size, fps
        self._last_box: np.ndarray | None = None
        self._last_frame = -(10**9)
        self._frame = -1

    def close(self) -> None:
        self._pose.close()

    def __enter__(self) -> PoseEstimator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def process(self, image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """One downscaled BGR frame -> (33, 3) image landmarks in full-res pixels, (33, 3) world, accepted."""
        import cv2  # noqa: PLC0415

        self._frame += 1
        empty = np.full((NUM_LANDMARKS, 3), np.nan)
        empty_img = empty.copy()
        empty_img[:, 2] = 0.0
        result = self._pose.process(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB))
        if result.pose_landmarks is None or result.pose_world_landmarks is None:
            return empty_img, empty, False
        W, H = self.image_size
        img = np.array([(p.x * W, p.y * H, p.visibility) for p in result.pose_landmarks.landmark], dtype=np.float64)
        img[:, 2] = np.clip(img[:, 2], 0.0, 1.0)
        world = np.array([(p.x, p.y, p.z) for p in result.pose_world_landmarks.landmark], dtype=np.float64)
        box = landmark_bbox(img)
        if box is None:
            return empty_img, empty, False
        recent = (self._frame - self._last_frame) / self.fps <= self.config.identity_gap_s
        if recent and self._last_box is not None and box_iou(box, self._last_box) < self.config.identity_iou:
            return empty_img, empty, False
        self._last_box, self._last_frame = box, self._frame
        return img, world, True


def mediapipe_to_coco17(image_landmarks: np.ndarray) -> np.ndarray:
    """(..., 33, 3) MediaPipe image landmarks -> (..., 17, 3) COCO-17 x, y, confidence (visibility)."""
    out = np.asarray(image_landmarks, dtype=np.float64)[..., COCO17_FROM_MP, :].copy()
    out[..., 2] = np.nan_to_num(np.clip(out[..., 2], 0.0, 1.0), nan=0.0)
    return out


def track_bboxes(image_landmarks: np.ndarray, present: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(T, 33, 3) -> (T, 4) boxes; frames without a person get the nearest detected frame's box (or the image)."""
    T = image_landmarks.shape[0]
    W, H = image_size
    boxes = np.tile(np.array([0.0, 0.0, W, H]), (T, 1))
    have = np.zeros(T, dtype=bool)
    for t in range(T):
        if present[t]:
            b = landmark_bbox(image_landmarks[t])
            if b is not None:
                boxes[t], have[t] = np.clip(b, [0, 0, 0, 0], [W, H, W, H]), True
    if have.any():
        idx = np.flatnonzero(have)
        nearest = idx[np.abs(np.arange(T)[:, None] - idx[None, :]).argmin(1)]
        boxes = boxes[nearest]
    return boxes

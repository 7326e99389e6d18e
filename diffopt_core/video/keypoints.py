"""2D and 3D body landmarks with MediaPipe Pose (legacy `mp.solutions.pose`, models shipped in the wheel).

MediaPipe gives 33 landmarks per frame: image landmarks normalised to [0, 1] (converted here to full-resolution
pixels, x right, y down) with a visibility in [0, 1], and metric "world" landmarks in metres with the origin at
the hip centre and axes aligned with the camera (x right, y down, z away from the camera, as OpenCV's camera
frame). One person is tracked: MediaPipe's tracker follows the person it detected; a person whose box does not overlap
the last accepted box (within `identity_gap_s`) is taken for somebody else, and one mostly outside the image
(low mean visibility) is not accepted; then a single-image search runs on a crop around the followed person, or
on the central part of the frame when nobody is followed yet (so the most central person is preferred). Frames without an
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
    """1 = full, the only landmark model the mediapipe 0.10.14 wheel ships (lite = 0 and heavy = 2 are downloaded
    at first use, which cannot work offline)."""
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
    min_mean_visibility: float = 0.5
    """A person whose COCO-17 landmarks have a lower mean visibility (mostly outside the image) is not accepted."""
    central_fraction: float = 0.6
    """Width of the central crop searched when no person is being followed, as a fraction of the frame width."""
    crop_margin: float = 0.5
    """The followed person's box grows by this fraction on each side to give the re-detection crop."""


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
        if config.model_complexity != 1:
            raise VideoError(f"model_complexity {config.model_complexity} needs a model download; the wheel ships "
                             "only the full model (model_complexity=1)")
        self._mp = _import_mediapipe()
        self.config, self.image_size, self.fps = config, image_size, fps
        self._pose = self._make(static=False)
        self._search = None
        self._last_box: np.ndarray | None = None
        self._last_frame = -(10**9)
        self._frame = -1

    def _make(self, static: bool):
        c = self.config
        return self._mp.solutions.pose.Pose(
            static_image_mode=static, model_complexity=c.model_complexity, smooth_landmarks=c.smooth_landmarks,
            enable_segmentation=False, min_detection_confidence=c.min_detection_confidence,
            min_tracking_confidence=c.min_tracking_confidence)

    def close(self) -> None:
        self._pose.close()
        if self._search is not None:
            self._search.close()

    def __enter__(self) -> PoseEstimator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self, solution, image_bgr: np.ndarray, crop: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray] | None:
        import cv2  # noqa: PLC0415

        x0, y0, x1, y1 = crop
        result = solution.process(cv2.cvtColor(image_bgr[y0:y1, x0:x1], cv2.COLOR_BGR2RGB))
        if result.pose_landmarks is None or result.pose_world_landmarks is None:
            return None
        s = self.image_size[0] / image_bgr.shape[1]  # downscaled -> full-resolution pixels
        img = np.array([((x0 + p.x * (x1 - x0)) * s, (y0 + p.y * (y1 - y0)) * s, p.visibility)
                        for p in result.pose_landmarks.landmark], dtype=np.float64)
        img[:, 2] = np.clip(img[:, 2], 0.0, 1.0)
        world = np.array([(p.x, p.y, p.z) for p in result.pose_world_landmarks.landmark], dtype=np.float64)
        return img, world

    def _accept(self, found: tuple[np.ndarray, np.ndarray] | None, recent: bool) -> np.ndarray | None:
        if found is None or found[0][COCO17_FROM_MP, 2].mean() < self.config.min_mean_visibility:
            return None
        box = landmark_bbox(found[0])
        if box is None:
            return None
        if recent and self._last_box is not None and box_iou(box, self._last_box) < self.config.identity_iou:
            return None
        return box

    def _search_crop(self, image_bgr: np.ndarray, recent: bool) -> tuple[int, int, int, int]:
        h, w = image_bgr.shape[:2]
        if recent and self._last_box is not None:
            b = self._last_box * (w / self.image_size[0])
            mx, my = self.config.crop_margin * (b[2] - b[0]), self.config.crop_margin * (b[3] - b[1])
            return (int(max(0, b[0] - mx)), int(max(0, b[1] - my)), int(min(w, b[2] + mx)), int(min(h, b[3] + my)))
        half = 0.5 * self.config.central_fraction * w
        return int(w / 2 - half), 0, int(w / 2 + half), h

    def process(self, image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """One downscaled BGR frame -> (33, 3) image landmarks in full-res pixels, (33, 3) world, accepted.

        The tracker runs on the whole frame; when its person is not acceptable (another person, mostly outside
        the image, or none), a single-image search runs on a crop around the followed person or, when nobody is
        followed, on the central part of the frame."""
        self._frame += 1
        h, w = image_bgr.shape[:2]
        recent = (self._frame - self._last_frame) / self.fps <= self.config.identity_gap_s
        found = self._run(self._pose, image_bgr, (0, 0, w, h))
        box = self._accept(found, recent)
        if box is None:
            if self._search is None:
                self._search = self._make(static=True)
            found = self._run(self._search, image_bgr, self._search_crop(image_bgr, recent))
            box = self._accept(found, recent)
        if box is None:
            empty = np.full((NUM_LANDMARKS, 3), np.nan)
            empty_img = empty.copy()
            empty_img[:, 2] = 0.0
            return empty_img, empty, False
        self._last_box, self._last_frame = box, self._frame
        return found[0], found[1], True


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

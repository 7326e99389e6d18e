"""Contact sheet of tracked frames with the COCO-17 keypoints drawn (PNG), for checking a track by eye.

Keypoints are in full-resolution pixels (x right, y down); tiles are the downscaled frames, so points are
divided by each frame's scale. Joints with confidence below `min_conf` are not drawn.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from diffopt_core.errors import VideoError

COCO_EDGES = ((0, 1), (0, 2), (1, 3), (2, 4), (5, 6), (5, 7), (7, 9), (6, 8), (8, 10), (5, 11), (6, 12),
              (11, 12), (11, 13), (13, 15), (12, 14), (14, 16))
_LEFT, _RIGHT, _MID = (0, 200, 255), (255, 160, 0), (80, 255, 80)  # BGR


def _color(k: int) -> tuple[int, int, int]:
    if k == 0:
        return _MID
    return _LEFT if k % 2 == 1 else _RIGHT


def draw_keypoints(image: np.ndarray, keypoints: np.ndarray, scale: float, min_conf: float = 0.3) -> np.ndarray:
    """Copy of a BGR frame with (17, 3) full-resolution keypoints drawn."""
    out = image.copy()
    pts = keypoints[:, :2] / scale
    ok = (keypoints[:, 2] >= min_conf) & np.isfinite(pts).all(1)
    r = max(2, int(round(max(out.shape[:2]) / 160)))
    for a, b in COCO_EDGES:
        if ok[a] and ok[b]:
            cv2.line(out, tuple(np.round(pts[a]).astype(int)), tuple(np.round(pts[b]).astype(int)), _color(b), r // 2 + 1,
                     cv2.LINE_AA)
    for k in np.flatnonzero(ok):
        cv2.circle(out, tuple(np.round(pts[k]).astype(int)), r, _color(int(k)), -1, cv2.LINE_AA)
    return out


def contact_sheet(tiles: list[tuple[int, np.ndarray, float, np.ndarray]], columns: int = 4, tile_width: int = 320) -> np.ndarray:
    """(frame index, BGR image, scale, (17, 3) keypoints) tiles -> one BGR sheet image."""
    if not tiles:
        raise VideoError("no frames to put on the contact sheet")
    drawn = []
    for index, image, scale, kp in tiles:
        img = draw_keypoints(image, kp, scale)
        h = int(round(img.shape[0] * tile_width / img.shape[1]))
        img = cv2.resize(img, (tile_width, h), interpolation=cv2.INTER_AREA)
        conf = float(kp[:, 2].mean())
        cv2.putText(img, f"#{index}  conf {conf:.2f}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, f"#{index}  conf {conf:.2f}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        drawn.append(img)
    tile_h = max(d.shape[0] for d in drawn)
    rows = -(-len(drawn) // columns)
    sheet = np.zeros((rows * tile_h, min(columns, len(drawn)) * tile_width, 3), dtype=np.uint8)
    for i, d in enumerate(drawn):
        r, c = divmod(i, columns)
        sheet[r * tile_h:r * tile_h + d.shape[0], c * tile_width:(c + 1) * tile_width] = d
    return sheet


def write_contact_sheet(path: str | Path, tiles: list[tuple[int, np.ndarray, float, np.ndarray]]) -> None:
    """Write the sheet as PNG."""
    if not cv2.imwrite(str(path), contact_sheet(tiles)):
        raise VideoError(f"could not write the contact sheet to {path}")

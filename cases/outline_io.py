"""The face's outline for a case (Photo.outline): from a detector's contour points or a segmentation mask.

Two sources, each giving labelled polylines (jaw, cheek_l, cheek_r, forehead) in px of the file they were
read from:
- a detector's face contour: the iBUG/dlib 68-point jaw line (points 0–16, image-left = the subject's right)
  or MediaPipe's face oval (36 points of the 468/478, FACEMESH_FACE_OVAL order);
- a segmentation of the face against the background: a mask image (non-zero = face) of the photograph's size,
  its outer contour cut into sectors about the mask's centroid.
The SDs are stated assumptions, not measured here (said in docs/case.md): a detector's contour points are
looser than its inner points (they slide along the edge), a mask's edge is good to a few px.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from digibot.schemas import OutlinePolyline

DETECTOR_SD_PX = 4.0  # per contour point of a detector's jaw line / face oval (assumed; docs/case.md)
SEGMENTATION_SD_PX = 3.0  # per point of a mask's edge (assumed; docs/case.md)
MASK_STEP_PX = 12.0  # spacing of the points kept along a mask's contour

# iBUG 68: 0 (image-left, the subject's right, at the ear) .. 8 (chin) .. 16; shared end points join the lines
IBUG_OUTLINE = {"cheek_r": list(range(0, 5)), "jaw": list(range(4, 13)), "cheek_l": list(range(12, 17))}
# MediaPipe FACEMESH_FACE_OVAL, from the forehead's top (10) round by the subject's left (454) and the chin (152)
MEDIAPIPE_OUTLINE = {
    "forehead": [54, 103, 67, 109, 10, 338, 297, 332, 284],
    "cheek_l": [284, 251, 389, 356, 454, 323, 361, 288],
    "jaw": [288, 397, 365, 379, 378, 400, 377, 152, 148, 176, 149, 150, 136, 172, 58],
    "cheek_r": [58, 132, 93, 234, 127, 162, 21, 54],
}
BY_COUNT = {68: IBUG_OUTLINE, 468: MEDIAPIPE_OUTLINE, 478: MEDIAPIPE_OUTLINE}


def from_detector(xy: np.ndarray, detail: str = "") -> list[OutlinePolyline]:
    """Labelled polylines from a detector's points xy (68, 2) iBUG or (468 | 478, 2) MediaPipe, px."""
    xy = np.asarray(xy, float)
    if xy.ndim != 2 or xy.shape[1] < 2 or len(xy) not in BY_COUNT:
        raise ValueError(f"outline: {len(xy)} detector points: expected 68 (iBUG) or 468/478 (MediaPipe)")
    return [OutlinePolyline(label=label, points_px=[tuple(map(float, xy[i, :2])) for i in idx],
                            sd_px=DETECTOR_SD_PX, source="detector", detail=detail)
            for label, idx in BY_COUNT[len(xy)].items()]


def sector_of(angle_deg: np.ndarray) -> np.ndarray:
    """The label index (0 jaw, 1 cheek_l, 2 forehead, 3 cheek_r) of image directions from the face's centre
    (degrees, atan2(v, u): 90 is down). Jaw: within 55° of straight down; forehead: within 35° of straight up;
    the rest is the cheek on its side (image-right is the subject's LEFT)."""
    a = (np.asarray(angle_deg, float) + 360.0) % 360.0
    out = np.where((a > 270) | (a < 90), 1, 3)  # image-right (u > 0) is the subject's left
    out[np.abs(a - 90) <= 55] = 0
    out[np.abs(a - 270) <= 35] = 2
    return out


SECTOR_LABELS = ("jaw", "cheek_l", "forehead", "cheek_r")


def from_mask(mask: np.ndarray, detail: str = "", step_px: float = MASK_STEP_PX) -> list[OutlinePolyline]:
    """Labelled polylines of a face mask's outer contour ((H, W), non-zero = face): points every step_px
    along the largest contour, cut into sectors about its centroid (sector_of), each sector one polyline."""
    import cv2

    m = (np.asarray(mask) > 0).astype(np.uint8)
    if m.ndim != 2 or not m.any():
        raise ValueError("outline mask: no face pixels (non-zero) in the mask")
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(cs, key=cv2.contourArea)[:, 0, :].astype(float)
    if len(c) < 8:
        raise ValueError("outline mask: the face region is too small for an outline")
    seg = np.linalg.norm(np.diff(np.vstack((c, c[:1])), axis=0), axis=1)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    closed = np.vstack((c, c[:1]))
    q = np.arange(0.0, s[-1], step_px)
    pts = np.stack((np.interp(q, s, closed[:, 0]), np.interp(q, s, closed[:, 1])), axis=1)
    centre = c.mean(axis=0)
    lab = sector_of(np.degrees(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0])))
    out = []
    for k, label in enumerate(SECTOR_LABELS):
        idx = np.flatnonzero(lab == k)
        if len(idx) < 2:
            continue
        # the contour is closed: start the run after its largest gap, so a sector is one ordered polyline
        gaps = np.diff(np.concatenate((idx, idx[:1] + len(pts))))
        start = int(np.argmax(gaps)) + 1
        run = np.roll(idx, -start)
        out.append(OutlinePolyline(label=label, points_px=[tuple(map(float, pts[i])) for i in run],
                                   sd_px=SEGMENTATION_SD_PX, source="segmentation", detail=detail))
    return out


def read_mask(path: str | Path, size: tuple[int, int]) -> np.ndarray:
    """A mask image (any format digibot reads) of the photograph's size (W, H): (H, W) bool, non-zero = face.
    ValueError naming the file for a wrong size."""
    from digibot.imageio import read_rgb

    img = read_rgb(Path(path))
    if (img.shape[1], img.shape[0]) != tuple(size):
        raise ValueError(f"{path}: the mask is {img.shape[1]}×{img.shape[0]} px but the photograph is "
                         f"{size[0]}×{size[1]} px")
    return np.asarray(img).max(axis=2) > 0


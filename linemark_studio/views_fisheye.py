"""The fisheye views: each camera's image at display size with the vehicle boxes and the lines
projected back into it (pure drawing, no viser).

Lines are ego-frame segments on the ground (z = 0); they are densely sampled and projected with
:func:`linemark.geometry.ipm.ground_to_pixel`, because straight ground lines are curves in a
fisheye image. Boxes are XYXY in full-resolution image pixels and scaled to the display size.
"""

from __future__ import annotations

import cv2
import numpy as np

from annotations import LabelSchema
from linemark.geometry.ipm import ground_to_pixel
from linemark.geometry.rig import RigCamera
from linemark.structures import LineDetections, VehicleBoxes

BOX_COLOR = (255, 80, 40)
GT_BOX_COLOR = (255, 255, 255)


def sample_segment(p0, p1, step_m: float = 0.1) -> np.ndarray:
    """(N, 2) points every ``step_m`` metres from ``p0`` to ``p1`` (both included)."""
    p0, p1 = np.asarray(p0, float)[:2], np.asarray(p1, float)[:2]
    n = max(2, int(np.ceil(np.linalg.norm(p1 - p0) / step_m)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return p0 + (p1 - p0) * t


def project_polyline(cam: RigCamera, points_m: np.ndarray, scale: float, step_m: float = 0.1) -> list[np.ndarray]:
    """Ego ground polyline (K, 2) -> list of display-pixel polylines (pieces split where unseen)."""
    pts = np.asarray(points_m, float)
    if len(pts) < 2:
        return []
    dense = np.concatenate([sample_segment(a, b, step_m) for a, b in zip(pts[:-1], pts[1:], strict=True)])
    px = ground_to_pixel(cam, dense) * scale
    w, h = cam.image_size[0] * scale, cam.image_size[1] * scale
    ok = np.all(np.isfinite(px), axis=1)
    ok &= (px[:, 0] > -w) & (px[:, 0] < 2 * w) & (px[:, 1] > -h) & (px[:, 1] < 2 * h)
    pieces, cur = [], []
    for good, p in zip(ok, px, strict=True):
        if good:
            cur.append(p)
        elif cur:
            pieces.append(np.array(cur))
            cur = []
    if cur:
        pieces.append(np.array(cur))
    return [p for p in pieces if len(p) >= 2]


def draw_boxes(img: np.ndarray, boxes: VehicleBoxes, scale: float, color, thickness: int = 2, label: bool = True) -> None:
    for k in range(len(boxes)):
        x0, y0, x1, y1 = (boxes.boxes_xyxy[k] * scale).round().astype(int)
        cv2.rectangle(img, (x0, y0), (x1, y1), color, thickness, cv2.LINE_AA)
        if label and boxes.scores[k] < 1.0:
            cv2.putText(img, f"{boxes.scores[k]:.2f}", (x0 + 2, max(10, y0 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                        color, 1, cv2.LINE_AA)


def render_fisheye(display: np.ndarray, cam: RigCamera, scale: float, schema: LabelSchema, *,
                   boxes: VehicleBoxes | None = None, gt_boxes: VehicleBoxes | None = None,
                   lines: LineDetections | None = None, gt_lines=None, show_boxes: bool = True,
                   show_lines: bool = True, show_gt: bool = True) -> np.ndarray:
    """(h, w, 3) display image with overlays. ``scale``: display px per full-image px."""
    img = np.ascontiguousarray(display).copy()
    if show_gt and gt_lines:
        for ln in gt_lines:
            for piece in project_polyline(cam, np.asarray(ln.points_m), scale):
                cv2.polylines(img, [piece.round().astype(np.int32).reshape(-1, 1, 2)], False, (255, 255, 255), 1,
                              cv2.LINE_AA)
    if show_lines and lines is not None:
        for k in range(len(lines)):
            col = schema.by_id(int(lines.type[k])).color if lines.accepted[k] else (255, 40, 40)
            for piece in project_polyline(cam, lines.extent_m[k], scale):
                cv2.polylines(img, [piece.round().astype(np.int32).reshape(-1, 1, 2)], False, col, 2, cv2.LINE_AA)
    if show_gt and gt_boxes is not None:
        draw_boxes(img, gt_boxes, scale, GT_BOX_COLOR, 1, label=False)
    if show_boxes and boxes is not None:
        draw_boxes(img, boxes, scale, BOX_COLOR, 2)
    cv2.putText(img, cam.name.value, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, cam.name.value, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 0), 1, cv2.LINE_AA)
    return img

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


def densify(points_m: np.ndarray, step_m: float) -> np.ndarray:
    """(K, 2) polyline -> (M, 2) points at most ``step_m`` apart (vertices kept)."""
    p = np.asarray(points_m, float)[:, :2]
    if len(p) < 2:
        return p
    seg = np.diff(p, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step_m).astype(int))
    t = np.concatenate([np.arange(k) / k for k in n])
    idx = np.repeat(np.arange(len(seg)), n)
    return np.concatenate([p[idx] + seg[idx] * t[:, None], p[-1:]])


def project_polylines(cam: RigCamera, polylines: list[np.ndarray], scale: float, step_m: float | None = 0.2
                      ) -> list[list[np.ndarray]]:
    """Ego ground polylines -> per polyline, the display-pixel pieces where the camera sees them.

    ``step_m`` None: the polylines are already densified (see :func:`densify`).

    All points of all polylines go through one :func:`ground_to_pixel` call (one per camera and
    frame keeps a redraw cheap); pieces split where points leave the field of view, found for all
    polylines at once (runs of visible points, never across two polylines).
    """
    dense = polylines if step_m is None else [densify(p, step_m) for p in polylines]
    if not dense or sum(len(d) for d in dense) == 0:
        return [[] for _ in polylines]
    allp = np.concatenate(dense)
    px = ground_to_pixel(cam, allp) * scale
    w, h = cam.image_size[0] * scale, cam.image_size[1] * scale
    ok = np.all(np.isfinite(px), axis=1) & (px[:, 0] > -w) & (px[:, 0] < 2 * w) & (px[:, 1] > -h) & (px[:, 1] < 2 * h)
    lens = np.array([len(d) for d in dense])
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    # visible flags with a False between consecutive polylines: runs cannot cross a boundary
    flags = np.zeros(len(ok) + len(dense) + 1, np.int8)
    pos = np.arange(len(ok)) + np.repeat(np.arange(len(dense)), lens) + 1
    flags[pos] = ok
    edges = np.flatnonzero(np.diff(flags)) + 1
    a, b = edges[::2], edges[1::2]  # runs [a, b) of flag positions
    keep = b - a >= 2
    a, b = a[keep], b[keep]
    owner = np.searchsorted(starts + np.arange(len(dense)) + 1, a, side="right") - 1
    out: list[list[np.ndarray]] = [[] for _ in dense]
    for k, i0, i1 in zip(owner.tolist(), (a - owner - 1).tolist(), (b - owner - 1).tolist(), strict=True):
        out[k].append(px[i0:i1])
    return out


def project_polyline(cam: RigCamera, points_m: np.ndarray, scale: float, step_m: float = 0.2) -> list[np.ndarray]:
    """One ego ground polyline (K, 2) -> its display-pixel pieces (see :func:`project_polylines`)."""
    return project_polylines(cam, [np.asarray(points_m, float)], scale, step_m)[0]


def draw_boxes(img: np.ndarray, boxes: VehicleBoxes, scale: float, color, thickness: int = 2, label: bool = True) -> None:
    """Each box, its score (``label``, below 1), and its ground-contact key point (the boundary line's: a cross)
    with, where the refiner gave one, a circle of its spread (``contact_spread_px``: the larger, the less sure)."""
    for k in range(len(boxes)):
        x0, y0, x1, y1 = (boxes.boxes_xyxy[k] * scale).round().astype(int)
        cv2.rectangle(img, (x0, y0), (x1, y1), color, thickness, cv2.LINE_8)  # axis-aligned: no AA needed
        if label and boxes.scores[k] < 1.0:
            cv2.putText(img, f"{boxes.scores[k]:.2f}", (x0 + 2, max(10, y0 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                        color, 1, cv2.LINE_AA)
        uv = boxes.contact_uv[k]
        if np.isfinite(uv).all():
            c = (int(round(float(uv[0]) * scale)), int(round(float(uv[1]) * scale)))
            cv2.drawMarker(img, c, color, cv2.MARKER_CROSS, 7, 1, cv2.LINE_8)
            sp = float(boxes.contact_spread_px[k])
            if np.isfinite(sp):
                cv2.circle(img, c, max(2, int(round(sp * scale))), color, 1, cv2.LINE_AA)


def render_fisheye(display: np.ndarray, cam: RigCamera, scale: float, schema: LabelSchema, *,
                   boxes: VehicleBoxes | None = None, gt_boxes: VehicleBoxes | None = None,
                   lines: LineDetections | None = None, gt_lines=None, gt_dense: list[np.ndarray] | None = None,
                   lines_dense: list[np.ndarray] | None = None,
                   show_boxes: bool = True, show_lines: bool = True, show_gt: bool = True) -> np.ndarray:
    """(h, w, 3) display image with overlays. ``scale``: display px per full-image px.

    Ground-truth lines come as ``GtLine`` s (``gt_lines``) or already densified (``gt_dense``, shared by
    the four cameras of a frame)."""
    img = np.ascontiguousarray(display).copy()
    polys, styles = [], []
    if show_gt:
        if gt_dense is None and gt_lines:
            gt_dense = [densify(np.asarray(ln.points_m, float), 0.2) for ln in gt_lines]
        for d in gt_dense or []:
            polys.append(d)
            styles.append(((255, 255, 255), 1))
    if show_lines and lines is not None:
        dense = lines_dense if lines_dense is not None else [densify(lines.extent_m[k], 0.2) for k in range(len(lines))]
        for k in range(len(lines)):
            polys.append(dense[k])
            styles.append((schema.by_id(int(lines.type[k])).color if lines.accepted[k] else (255, 40, 40), 2))
    # consecutive polylines of one style go in one cv2.polylines call (same drawing order, same pixels)
    batch: list[np.ndarray] = []
    style = None
    for pieces, st in zip([*project_polylines(cam, polys, scale, step_m=None), []], [*styles, None], strict=True):
        if st != style or st is None:
            if batch:
                cv2.polylines(img, batch, False, style[0], style[1], cv2.LINE_AA if style[1] > 1 else cv2.LINE_8)
            batch, style = [], st
        batch.extend(p.round().astype(np.int32).reshape(-1, 1, 2) for p in pieces)
    if show_gt and gt_boxes is not None:
        draw_boxes(img, gt_boxes, scale, GT_BOX_COLOR, 1, label=False)
    if show_boxes and boxes is not None:
        draw_boxes(img, boxes, scale, BOX_COLOR, 2)
    cv2.putText(img, cam.name.value, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, cam.name.value, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 0), 1, cv2.LINE_AA)
    return img

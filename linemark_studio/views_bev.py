"""The BEV view: the stitched BEV image with its overlays baked in (pure drawing, no viser).

Overlays (each toggles on its own): the segmentation mask per class in the schema's colours, the
ground-truth lines, the raw fitted lines, the filtered lines (rejected ones dashed and crossed) with
their sigma beside each line and the parked cars' key points the boundary line runs through, and the
annotator's label mask. Line geometry comes in ego metres
(``LineDetections.extent_m``, ``GtLine.points_m``) and is drawn through ``BevSpec.ego_to_bev_px``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from annotations import LabelSchema
from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType
from linemark.structures import BevMasks, LineDetections

GT_COLOR = (255, 255, 255)
REJECTED_COLOR = (255, 40, 40)
KEYPOINT_COLOR = (255, 255, 255)   # a parked car's key point before the contact-shadow refinement


@dataclass(frozen=True)
class Overlays:
    """Which overlays are drawn (per client)."""

    mask: bool = True
    gt: bool = True
    raw: bool = False
    filtered: bool = True
    sigma: bool = True
    boxes: bool = True
    labels: bool = True
    boundary: bool = True

    LABELS = {
        "mask": "Segmentation mask", "gt": "Ground truth", "raw": "Raw fitted lines",
        "filtered": "Filtered lines", "sigma": "Sigma labels", "boxes": "Vehicle boxes",
        "labels": "Label mask (annotations)", "boundary": "Vehicle boundary (from boxes)",
    }


def blend_mask(img: np.ndarray, labels: np.ndarray, colors: dict[int, tuple[int, int, int]], alpha: float) -> None:
    """Tint ``img`` (H, W, 3) uint8 in place where ``labels`` (H, W) holds a class of ``colors``."""
    lut = np.zeros((256, 1, 3), np.uint8)
    used = np.zeros(256, np.uint8)
    for cls_id, col in colors.items():
        lut[int(cls_id), 0] = col
        used[int(cls_id)] = 255
    lab = np.ascontiguousarray(labels, np.uint8)
    sel = cv2.LUT(lab, used)  # table lookups (cv2.LUT) instead of numpy fancy indexing: ~10x faster
    if not cv2.countNonZero(sel):
        return
    over = cv2.LUT(cv2.merge([lab, lab, lab]), lut)
    blended = cv2.addWeighted(img, 1.0 - alpha, over, alpha, 0.0)
    cv2.copyTo(blended, sel, img)


def _poly(img, pts_px: np.ndarray, color, thickness: int, dashed: bool = False) -> None:
    pts = np.asarray(pts_px, np.float64)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 2:
        return
    if not dashed:
        cv2.polylines(img, [np.round(pts).astype(np.int32).reshape(-1, 1, 2)], False, color, thickness, cv2.LINE_AA)
        return
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(2, int(np.linalg.norm(b - a) / 8))
        ts = np.linspace(0, 1, n + 1)
        for k in range(0, n, 2):
            p, q = a + (b - a) * ts[k], a + (b - a) * ts[k + 1]
            cv2.line(img, tuple(np.round(p).astype(int)), tuple(np.round(q).astype(int)), color, thickness, cv2.LINE_AA)


def _text(img, text: str, org, color, scale: float = 0.4) -> None:
    org = (int(min(max(org[0], 2), img.shape[1] - 40)), int(min(max(org[1], 12), img.shape[0] - 4)))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def draw_lines(img: np.ndarray, lines: LineDetections, spec: BevSpec, schema: LabelSchema, *, thickness: int = 2,
               sigma: bool = False, dashed_rejected: bool = True, color_override=None) -> None:
    """Draw each line's visible segment (``extent_m``) in its type colour; rejected ones dashed, red X."""
    for k in range(len(lines)):
        seg = spec.ego_to_bev_px(lines.extent_m[k])
        col = color_override or schema.by_id(int(lines.type[k])).color
        ok = bool(lines.accepted[k])
        _poly(img, seg, col if ok else REJECTED_COLOR, thickness, dashed=dashed_rejected and not ok)
        mid = seg.mean(axis=0)
        if not ok and np.all(np.isfinite(mid)):
            m = tuple(np.round(mid).astype(int))
            cv2.drawMarker(img, m, REJECTED_COLOR, cv2.MARKER_TILTED_CROSS, 10, 2)
        if sigma and np.isfinite(lines.sigma[k]) and np.all(np.isfinite(mid)):
            _text(img, f"s={lines.sigma[k]:.2f}", (mid[0] + 6, mid[1] - 4), col if ok else REJECTED_COLOR)


def draw_gt_lines(img: np.ndarray, gt_lines, spec: BevSpec, thickness: int = 1) -> None:
    """Ground-truth polylines (thin white; dashed lines dashed)."""
    for ln in gt_lines or []:
        _poly(img, spec.ego_to_bev_px(np.asarray(ln.points_m)), GT_COLOR, thickness, dashed=bool(ln.dashed))


def draw_cars(img: np.ndarray, cars_m: np.ndarray, spec: BevSpec, color,
              keypoints_m: np.ndarray | None = None) -> None:
    """The parked cars (K, 2) ego m, the points the boundary line runs through: small diamonds. With
    ``keypoints_m`` (K, 2), the same cars' key points before the contact-shadow refinement: where a car was moved,
    a white ring at its key point and a thin line to the diamond (how far, and which way, the refinement moved it)."""
    cars = np.asarray(cars_m, float).reshape(-1, 2)
    px = spec.ego_to_bev_px(cars).tolist()
    if keypoints_m is not None and len(keypoints_m) == len(cars):
        keys = np.asarray(keypoints_m, float).reshape(-1, 2)
        moved = np.any(keys != cars, axis=1).tolist()
        for (u0, v0), (u, v), m in zip(spec.ego_to_bev_px(keys).tolist(), px, moved, strict=True):
            if m and np.isfinite([u0, v0, u, v]).all():
                a, b = (int(round(u0)), int(round(v0))), (int(round(u)), int(round(v)))
                cv2.line(img, a, b, KEYPOINT_COLOR, 1, cv2.LINE_AA)
                cv2.circle(img, a, 4, KEYPOINT_COLOR, 1, cv2.LINE_AA)
    for u, v in px:
        if np.isfinite(u) and np.isfinite(v):
            cv2.drawMarker(img, (int(round(u)), int(round(v))), color, cv2.MARKER_DIAMOND, 9, 2, cv2.LINE_AA)


def render_bev(bev: np.ndarray, spec: BevSpec, schema: LabelSchema, ov: Overlays, *,
               masks: BevMasks | None = None, gt=None, raw: LineDetections | None = None,
               filtered: LineDetections | None = None, label_mask: np.ndarray | None = None,
               boundary: LineDetections | None = None, error: str | None = None,
               cars_m: np.ndarray | None = None, keypoints_m: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB: ``bev`` with the enabled overlays (inputs may be None when absent); the
    parked cars ``cars_m`` are drawn with the filtered lines, in the boundary line's colour, and where the
    contact-shadow refinement moved one, its key point ``keypoints_m`` (:func:`draw_cars`)."""
    img = np.ascontiguousarray(bev).copy()
    if ov.mask and masks is not None:
        blend_mask(img, masks.labels, schema.mask_colors, 0.55)
    if ov.labels and label_mask is not None and label_mask.any():
        blend_mask(img, label_mask, schema.mask_colors, 0.8)
    if ov.gt and gt is not None:
        draw_gt_lines(img, getattr(gt, "lines", None), spec)
    if ov.raw and raw is not None:
        draw_lines(img, raw, spec, schema, thickness=1, color_override=(200, 200, 200), dashed_rejected=False)
    if ov.filtered and cars_m is not None and len(cars_m):
        draw_cars(img, cars_m, spec, schema.by_id(int(LandmarkType.VEHICLE_BOUNDARY)).color, keypoints_m)
    if ov.filtered and filtered is not None:
        draw_lines(img, filtered, spec, schema, thickness=2, sigma=ov.sigma)
    if ov.boundary and boundary is not None:
        draw_lines(img, boundary, spec, schema, thickness=2, sigma=False)
    if error:
        _text(img, error[:70], (6, 18), (255, 80, 80), 0.4)
    return img

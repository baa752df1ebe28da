"""Measuring ground-truth consistency: do GT lines land on their painted pixels, do boxes fit?

Used by the tests and ``benchmarks/bench_generate.py`` to report numbers (issue 3, "Must show" 1).

* :func:`bev_line_offsets` / :func:`fisheye_line_offsets`: for points along a GT line, sample the
  image across the line and find the painted stripe's middle (midpoint of the half-maximum edges of
  the paint response); the offset is its signed distance from the projected GT centreline, in pixels.
* :func:`box_iou_vs_silhouette`: IoU between each GT box and the box of the vehicle's rendered
  pixels in the object-id buffer.
"""

from __future__ import annotations

import cv2
import numpy as np

from linemark.data.ground_truth import FrameGroundTruth, GtLine
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, RigCamera


def _paint_response(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 image sampled at (N, 2) pixels -> (N,) float32 (R + G) / 2 (white and yellow
    paint are both bright in R and G; grey concrete is not)."""
    mx = np.ascontiguousarray(pts[:, 0], np.float32).reshape(1, -1)
    my = np.ascontiguousarray(pts[:, 1], np.float32).reshape(1, -1)
    s = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT).reshape(-1, 3).astype(np.float32)
    return (s[:, 0] + s[:, 1]) / 2


def profile_centroids(img: np.ndarray, centres: np.ndarray, normals: np.ndarray, half_px: np.ndarray,
                      min_contrast: float = 12.0) -> np.ndarray:
    """Signed offset (N,) in pixels of the painted stripe's middle from each projected GT centre point;
    NaN where there is no paint contrast.

    ``centres`` (N, 2) projected GT centreline points, ``normals`` (N, 2) unit image normals,
    ``half_px`` (N,) half paint width in pixels. Across the line (window +-(1.6 half + 1) px, 0.1 px
    steps) the response above the floor level (median just outside the window) is thresholded at half
    its maximum; the stripe's middle is the midpoint of the two interpolated half-maximum crossings
    (unlike a centroid, this is not pulled towards the nearer, larger-looking side of the stripe).
    """
    out = np.full(len(centres), np.nan)
    for k in range(len(centres)):
        s = 1.6 * half_px[k] + 1.0
        n = int(np.ceil(s / 0.1))
        t = np.linspace(-n * 0.1, n * 0.1, 2 * n + 1)
        tb = np.concatenate([np.linspace(-s - 2.0, -s - 0.5, 4), np.linspace(s + 0.5, s + 2.0, 4)])
        r = _paint_response(img, centres[k] + t[:, None] * normals[k])
        floor = float(np.median(_paint_response(img, centres[k] + tb[:, None] * normals[k])))
        w = r - floor
        j = int(np.argmax(w))
        if w[j] < min_contrast:
            continue
        half = 0.5 * w[j]
        lo = j
        while lo > 0 and w[lo - 1] >= half:
            lo -= 1
        hi = j
        while hi < len(w) - 1 and w[hi + 1] >= half:
            hi += 1
        if lo == 0 or hi == len(w) - 1:
            continue  # stripe not bounded inside the window (another marking touches it)
        left = t[lo - 1] + (half - w[lo - 1]) / (w[lo] - w[lo - 1]) * (t[lo] - t[lo - 1])
        right = t[hi] + (w[hi] - half) / (w[hi] - w[hi + 1]) * (t[hi + 1] - t[hi])
        out[k] = 0.5 * (left + right)
    return out


def _samples(line: GtLine, step_m: float, end_margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (K, 2) along a straight GT line (ego metres) and its unit normal (2,)."""
    a, b = line.points_m[0], line.points_m[-1]
    length = float(np.linalg.norm(b - a))
    d = (b - a) / max(length, 1e-9)
    s = np.arange(end_margin_m, length - end_margin_m, step_m)
    return a + s[:, None] * d, np.array([-d[1], d[0]])


def bev_line_offsets(bev_image: np.ndarray, gt: FrameGroundTruth, spec: BevSpec, step_m: float = 0.25,
                     end_margin_m: float = 0.4) -> np.ndarray:
    """Offsets (BEV px) of every solid painted GT line in a stitched BEV image (NaN-free array)."""
    offs = []
    for ln in gt.lines:
        if ln.dashed or ln.width_m <= 0 or ln.type.mask_class is None or ln.role == "divider":
            continue
        pts, n = _samples(ln, step_m, end_margin_m)
        if not len(pts):
            continue
        c = spec.ego_to_bev_px(pts)
        n_px = spec.ego_to_bev_px(pts + n) - c
        n_px /= np.linalg.norm(n_px, axis=1, keepdims=True)
        half = np.full(len(c), ln.width_m / 2 / spec.m_per_px)
        h, w = spec.shape
        inside = (c[:, 0] > 6) & (c[:, 0] < w - 7) & (c[:, 1] > 6) & (c[:, 1] < h - 7)
        o = profile_centroids(bev_image, c[inside], n_px[inside], half[inside])
        offs.append(o[np.isfinite(o)])
    return np.concatenate(offs) if offs else np.zeros(0)


def fisheye_line_offsets(image: np.ndarray, ids: np.ndarray, floor_mask: np.ndarray, cam: RigCamera,
                         gt: FrameGroundTruth, min_half_px: float = 1.5, step_m: float = 0.25,
                         end_margin_m: float = 0.4) -> np.ndarray:
    """Offsets (fisheye px) of solid painted GT lines where the floor is seen unoccluded."""
    offs = []
    h, w = ids.shape
    for ln in gt.lines:
        if ln.dashed or ln.width_m <= 0 or ln.type.mask_class is None or ln.role == "divider":
            continue
        pts, n = _samples(ln, step_m, end_margin_m)
        if not len(pts):
            continue
        z = np.zeros((len(pts), 1))
        c = cam.project_ego(np.hstack([pts, z]))
        e1 = cam.project_ego(np.hstack([pts + n * ln.width_m / 2, z]))
        e0 = cam.project_ego(np.hstack([pts - n * ln.width_m / 2, z]))
        n_px = e1 - e0
        half = np.linalg.norm(n_px, axis=1) / 2
        with np.errstate(invalid="ignore"):
            n_px = n_px / np.linalg.norm(n_px, axis=1, keepdims=True)
        ok = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(n_px), axis=1) & (half >= min_half_px)
        for k in np.flatnonzero(ok):
            reach = 1.6 * half[k] + 3.5
            ends = np.array([c[k] - n_px[k] * reach, c[k] + n_px[k] * reach, c[k]])
            r = np.round(ends).astype(int)
            if (r[:, 0] < 1).any() or (r[:, 0] >= w - 1).any() or (r[:, 1] < 1).any() or (r[:, 1] >= h - 1).any():
                ok[k] = False
                continue
            line_px = np.round(c[k] + np.linspace(-reach, reach, 9)[:, None] * n_px[k]).astype(int)
            if ids[line_px[:, 1], line_px[:, 0]].any() or not floor_mask[line_px[:, 1], line_px[:, 0]].all():
                ok[k] = False
        if ok.any():
            o = profile_centroids(image, c[ok], n_px[ok], half[ok])
            offs.append(o[np.isfinite(o)])
    return np.concatenate(offs) if offs else np.zeros(0)


def silhouette_boxes(ids: np.ndarray, track_ids: np.ndarray) -> np.ndarray:
    """(N, 4) XYXY boxes of the rendered pixels of each track id (pixel edges: centre +-0.5); NaN if none."""
    out = np.full((len(track_ids), 4), np.nan, np.float32)
    for k, tid in enumerate(track_ids):
        v, u = np.nonzero(ids == tid)
        if len(u):
            out[k] = (u.min() - 0.5, v.min() - 0.5, u.max() + 0.5, v.max() + 0.5)
    return out


def iou_xyxy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise IoU of (N, 4) boxes."""
    x0, y0 = np.maximum(a[:, 0], b[:, 0]), np.maximum(a[:, 1], b[:, 1])
    x1, y1 = np.minimum(a[:, 2], b[:, 2]), np.minimum(a[:, 3], b[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    return inter / np.maximum(area(a) + area(b) - inter, 1e-9)


def box_iou_vs_silhouette(gt: FrameGroundTruth, ids_by_camera: dict) -> tuple[np.ndarray, np.ndarray]:
    """(IoU (N,), enclosed (N,) bool: the rendered pixels lie inside the GT box within 1 px)."""
    vb = gt.vehicles_2d
    ious = np.full(len(vb), np.nan)
    enclosed = np.zeros(len(vb), bool)
    for ci, cam in enumerate(CAMERA_ORDER):
        sel = np.flatnonzero(vb.camera == ci)
        if not len(sel):
            continue
        sil = silhouette_boxes(ids_by_camera[cam], vb.track_id[sel])
        box = vb.boxes_xyxy[sel]
        ious[sel] = iou_xyxy(box, sil)
        enclosed[sel] = ((sil[:, :2] >= box[:, :2] - 1.0) & (sil[:, 2:] <= box[:, 2:] + 1.0)).all(axis=1)
    return ious, enclosed


def alone_silhouette_boxes(gt: FrameGroundTruth, faces, luts: dict, T_world_ego: np.ndarray) -> np.ndarray:
    """(N, 4) boxes of each GT vehicle's pixels when rendered *alone* (no occluders, no ego body):
    the reference for the amodal GT boxes. ``faces`` is the frame's FaceSet, ``luts`` the renderer's."""
    from linemark.data.render import draw_faces

    vb = gt.vehicles_2d
    out = np.full((len(vb), 4), np.nan, np.float32)
    for k in range(len(vb)):
        cam = CAMERA_ORDER[int(vb.camera[k])]
        lut = luts[cam]
        keep = np.zeros(len(faces.part_centroids), bool)
        keep[np.unique(faces.part[faces.object_id == vb.track_id[k]])] = True
        w, h = lut.size
        img = np.zeros((h, w, 3), np.uint8)
        ids = np.zeros((h, w), np.uint16)
        sub = faces.select_parts(keep)
        draw_faces(lut, sub, T_world_ego, img, ids, np.zeros((len(sub.faces), 3), np.uint8))
        ids[~lut.valid] = 0
        out[k] = silhouette_boxes(ids, vb.track_id[k : k + 1])[0]
    return out

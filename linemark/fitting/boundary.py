"""The stationary-vehicle boundary line (paper §3.2.3 and §3.3.1 multi-view consistency).

1. key point of every (parked, confident) vehicle box not cut by the image border: the mid-point of its bottom edge, whose ego
   coordinates are (x, y, 0) — placed on the ground with the fisheye IPM
   (:func:`linemark.geometry.ipm.pixel_to_ground`, tabulated: :class:`GroundLut`). Known limitation,
   measured on the synthetic garage: under fisheye distortion this point is not the car's contact point
   (the box's mid column is not where the lane-facing edge touches the bottom row), typically 0.4-1.5 m
   towards the ego for side cameras (see ``docs/fitting.md``);
2. multi-view association: two key points from *different* cameras are the same car when they are
   within ``boundary_assoc_m`` (25 cm, paper §3.3.1); associated points are averaged;
3. per side (left y > 0, right y < 0), among the cars outside the ego's width and inside the BEV: the
   cars closest to the ego laterally (within ``boundary_lateral_tol_m`` of the nearest one);
4. the boundary is the line through them parallel to the ego heading (heading 0, lateral = the mean
   y of those cars), from the first to the last of them, padded by ``boundary_extent_pad_m`` (half a
   car's facing edge: the key point is the edge's middle) and clipped to the BEV.
"""

from __future__ import annotations

import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine
from linemark.geometry.bev import BevSpec
from linemark.geometry.ipm import pixel_to_ground
from linemark.geometry.rig import CAMERA_ORDER, Rig
from linemark.landmarks import LandmarkType
from linemark.structures import VehicleBoxes


class GroundLut:
    """The fisheye IPM (:func:`pixel_to_ground`) of one camera tabulated every ``step_px`` pixels
    (default: width / 320) and
    interpolated bilinearly: the exact IPM inverts the lens model iteratively (milliseconds per call), the
    table makes key points cost microseconds. Points outside the image, or next to a cell without ground
    (at the horizon, tens of metres away), are NaN."""

    def __init__(self, rig_camera, step_px: int | None = None) -> None:
        w, h = rig_camera.image_size
        step_px = step_px or max(1, int(round(w / 320)))   # same angular density at any image size
        self.cam, self.step = rig_camera, step_px
        us = np.arange(0, w + step_px, step_px, dtype=np.float64)
        vs = np.arange(0, h + step_px, step_px, dtype=np.float64)
        gu, gv = np.meshgrid(us, vs)
        self.table = pixel_to_ground(rig_camera, np.stack([gu.ravel(), gv.ravel()], 1))[:, :2].reshape(len(vs), len(us), 2)

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 2) ground (x, y) ego metres (NaN where the ray misses the ground)."""
        px = np.asarray(pixels, np.float64).reshape(-1, 2)
        ny, nx = self.table.shape[:2]
        f = px / self.step
        i0 = np.clip(np.floor(f).astype(int), 0, [nx - 2, ny - 2])
        a = np.clip(f - i0, 0, 1)
        t = self.table
        c00, c10 = t[i0[:, 1], i0[:, 0]], t[i0[:, 1], i0[:, 0] + 1]
        c01, c11 = t[i0[:, 1] + 1, i0[:, 0]], t[i0[:, 1] + 1, i0[:, 0] + 1]
        out = ((1 - a[:, :1]) * (1 - a[:, 1:]) * c00 + a[:, :1] * (1 - a[:, 1:]) * c10
               + (1 - a[:, :1]) * a[:, 1:] * c01 + a[:, :1] * a[:, 1:] * c11)
        outside = ~np.all((f >= 0) & (f <= [nx - 1, ny - 1]), axis=1)
        out[outside] = np.nan
        return out


_LUTS: dict[tuple[int, str], GroundLut] = {}


def _lut(rig: Rig, cam) -> GroundLut:
    key = (id(rig.cameras[cam]), str(cam))
    if key not in _LUTS or _LUTS[key].cam is not rig.cameras[cam]:
        _LUTS[key] = GroundLut(rig.cameras[cam])
    return _LUTS[key]


def vehicle_keypoints(vehicles: VehicleBoxes, rig: Rig, cfg: FittingConfig) -> tuple[np.ndarray, np.ndarray]:
    """Ground key points of the usable boxes -> ((M, 2) ego x, y metres, (M,) camera index)."""
    ok = vehicles.scores >= cfg.boundary_min_score
    if cfg.boundary_parked_only:
        ok &= vehicles.parked
    v = vehicles[ok]
    pts, cams = [], []
    for ci, cam in enumerate(CAMERA_ORDER):
        sel = v.camera == ci
        if not np.any(sel):
            continue
        b = v.boxes_xyxy[sel].astype(np.float64)
        # a box cut by the image border has no true bottom mid-point (the car continues outside)
        w, h = rig[cam].image_size
        b = b[(b[:, 3] < h - 1.5) & (b[:, 0] > 0.5) & (b[:, 2] < w - 1.5)]
        g = _lut(rig, cam)(np.stack([(b[:, 0] + b[:, 2]) / 2.0, b[:, 3]], axis=1))
        good = np.all(np.isfinite(g), axis=1)
        pts.append(g[good])
        cams.append(np.full(int(good.sum()), ci, np.int8))
    if not pts:
        return np.zeros((0, 2)), np.zeros(0, np.int8)
    return np.concatenate(pts), np.concatenate(cams)


def associate_views(points_m: np.ndarray, camera: np.ndarray, radius_m: float) -> np.ndarray:
    """Merge key points of different cameras closer than ``radius_m`` (union-find) -> (K, 2) cars."""
    n = len(points_m)
    parent = np.arange(n)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if n > 1:
        d = np.linalg.norm(points_m[:, None] - points_m[None], axis=2)
        ii, jj = np.nonzero((d < radius_m) & (camera[:, None] != camera[None]))
        for i, j in zip(ii, jj, strict=True):
            if i < j:
                parent[find(i)] = find(j)
    roots = np.array([find(i) for i in range(n)], np.int64)
    _, lab = np.unique(roots, return_inverse=True)
    cnt = np.bincount(lab).astype(np.float64)
    return np.stack([np.bincount(lab, points_m[:, 0]) / cnt, np.bincount(lab, points_m[:, 1]) / cnt], axis=1)


def fit_boundary(vehicles: VehicleBoxes, rig: Rig, spec: BevSpec, cfg: FittingConfig) -> list[FittedLine]:
    """Left and right stationary-vehicle boundary lines (0, 1 or 2 lines), in BEV px at ``spec``."""
    pts, cams = vehicle_keypoints(vehicles, rig, cfg)
    if len(pts) == 0:
        return []
    cars = associate_views(pts, cams, cfg.boundary_assoc_m)
    x_min, x_max, y_min, y_max = spec.extent_m
    half_width = rig.footprint.width_m / 2
    lat_abs = np.abs(cars[:, 1])
    near = (lat_abs <= min(cfg.boundary_max_lateral_m, max(-y_min, y_max))) & (lat_abs > half_width)
    near &= (cars[:, 0] >= x_min - cfg.boundary_extent_pad_m) & (cars[:, 0] <= x_max + cfg.boundary_extent_pad_m)
    lines = []
    for side in (1.0, -1.0):
        c = cars[near & (np.sign(cars[:, 1]) == side)]
        if len(c) == 0:
            continue
        lat = np.abs(c[:, 1])
        sel = c[lat <= lat.min() + cfg.boundary_lateral_tol_m]
        y = float(np.mean(sel[:, 1]))
        x0 = max(float(sel[:, 0].min()) - cfg.boundary_extent_pad_m, x_min)
        x1 = min(float(sel[:, 0].max()) + cfg.boundary_extent_pad_m, x_max)
        if x1 <= x0:
            continue
        p = spec.ego_to_bev_px(np.array([[(x0 + x1) / 2, y]]))[0]
        half = (x1 - x0) / 2 / spec.m_per_px
        lines.append(FittedLine(LandmarkType.VEHICLE_BOUNDARY, p, np.array([0.0, -1.0]), -half, half, len(sel)))
    return lines

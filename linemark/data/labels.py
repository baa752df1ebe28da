"""Ground truth of a frame from the world: landmark polylines in ego, the BEV mask, vehicle boxes.

* Painted lines: every :class:`~linemark.data.world.PaintStroke` whose polyline meets the BEV extent,
  moved into the ego frame and clipped to that extent (the designed marking: worn gaps included).
* BEV mask, anti-aliasing free: a BEV pixel gets a line class exactly when its centre falls inside a
  painted piece (the stroke's rectangle, per dash). Later classes win overlaps (median > lane > parking).
* The stationary-vehicle boundary line (paper §3.1): per side of the ego, among the parked cars on that
  side, take the mid-point of each car's lane-facing footprint edge (its key point); the cars closest to
  the ego laterally (within ``BOUNDARY_ROW_TOL_M`` of the closest) define one line parallel to the ego
  heading through the mean lateral position of their key points (the shared definition in
  :mod:`linemark.landmarks`, which the fitting applies to detected key points).
"""

from __future__ import annotations

import numpy as np

from linemark.data.ground import stroke_quad
from linemark.data.ground_truth import GtLine, GtVehicle
from linemark.data.world import PaintStroke, Vehicle
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, EgoFootprint
from linemark.geometry.transforms import inv_T
from linemark.landmarks import (
    BOUNDARY_MAX_LATERAL_M,
    BOUNDARY_PAD_M,
    BOUNDARY_ROW_TOL_M,
    LandmarkType,
    MaskClass,
)
from linemark.structures import VehicleBoxes

VB_LEFT_ID = 1_000_001
VB_RIGHT_ID = 1_000_002


def _to_ego(T_ego_world: np.ndarray, pts_w: np.ndarray) -> np.ndarray:
    return np.asarray(pts_w, float) @ T_ego_world[:2, :2].T + T_ego_world[:2, 3]


def _clip_segment(p0: np.ndarray, p1: np.ndarray, box: tuple[float, float, float, float]):
    """Liang-Barsky clip of segment p0-p1 to box (x_min, x_max, y_min, y_max); None if outside."""
    x_min, x_max, y_min, y_max = box
    d = p1 - p0
    t0, t1 = 0.0, 1.0
    for p, q in ((-d[0], p0[0] - x_min), (d[0], x_max - p0[0]), (-d[1], p0[1] - y_min), (d[1], y_max - p0[1])):
        if abs(p) < 1e-12:
            if q < 0:
                return None
            continue
        r = q / p
        if p < 0:
            t0 = max(t0, r)
        else:
            t1 = min(t1, r)
        if t0 > t1:
            return None
    return p0 + d * t0, p0 + d * t1


def clip_polyline(pts: np.ndarray, box) -> np.ndarray | None:
    """Clip a polyline (K, 2) to a box; returns the (first) inside part, or None."""
    out: list[np.ndarray] = []
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        c = _clip_segment(a, b, box)
        if c is None:
            if out:
                break
            continue
        if not out:
            out.append(c[0])
        elif np.linalg.norm(out[-1] - c[0]) > 1e-9:
            break
        out.append(c[1])
    if len(out) < 2 or np.linalg.norm(out[-1] - out[0]) < 1e-6:
        return None
    return np.array(out)


class PaintIndex:
    """The strokes of a world prepared for per-frame labelling: every painted piece as a world quad
    (Q, 4, 2) with its mask class (sorted so that median > lane > parking win overlaps), and each
    stroke's bounding circle for fast culling."""

    _PRIORITY = {LandmarkType.PARKING: 0, LandmarkType.LANE: 1, LandmarkType.MEDIAN: 2}

    def __init__(self, strokes: list[PaintStroke]) -> None:
        self.strokes = list(strokes)
        quads, cls = [], []
        for s in sorted(self.strokes, key=lambda s: self._PRIORITY.get(s.type, -1)):
            if s.type.mask_class is None:
                continue
            for p0, p1 in s.pieces():
                quads.append(stroke_quad(np.asarray(p0, float), np.asarray(p1, float), s.width_m))
                cls.append(int(s.type.mask_class))
        self.quads_w = np.array(quads, float).reshape(-1, 4, 2)
        self.quad_cls = np.array(cls, np.uint8)
        pts = [np.asarray(s.points_w, float) for s in self.strokes]
        self.centres = np.array([(p.min(axis=0) + p.max(axis=0)) / 2 for p in pts]).reshape(-1, 2)
        self.radii = np.array([np.linalg.norm(p.max(axis=0) - p.min(axis=0)) / 2 for p in pts]).reshape(-1)


def _index(strokes) -> PaintIndex:
    return strokes if isinstance(strokes, PaintIndex) else PaintIndex(strokes)


def _reach_m(spec: BevSpec) -> tuple[np.ndarray, float]:
    """Centre (ego xy) and radius of the BEV extent."""
    x0, x1, y0, y1 = spec.extent_m
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2]), float(np.hypot(x1 - x0, y1 - y0) / 2)


def painted_lines(strokes: list[PaintStroke] | PaintIndex, T_world_ego: np.ndarray, spec: BevSpec) -> list[GtLine]:
    """GtLines of every stroke meeting the BEV extent, in ego metres, clipped to it."""
    idx = _index(strokes)
    T_ego_world = inv_T(T_world_ego)
    box = spec.extent_m
    c, r = _reach_m(spec)
    near = np.linalg.norm(_to_ego(T_ego_world, idx.centres) - c, axis=1) <= r + idx.radii + 0.5 if len(idx.centres) else []
    out = []
    for k in np.flatnonzero(near):
        s = idx.strokes[k]
        clipped = clip_polyline(_to_ego(T_ego_world, s.points_w), box)
        if clipped is not None:
            out.append(GtLine(s.instance_id, s.type, clipped, s.dashed, s.colour, s.width_m, s.role))
    return out


def bev_mask(strokes: list[PaintStroke] | PaintIndex, T_world_ego: np.ndarray, spec: BevSpec) -> np.ndarray:
    """(H, W) uint8 MaskClass ids: a pixel is a line class iff its centre lies inside a painted piece."""
    idx = _index(strokes)
    mask = np.zeros(spec.shape, np.uint8)
    if not len(idx.quads_w):
        return mask
    T_ego_world = inv_T(T_world_ego)
    q = spec.ego_to_bev_px(_to_ego(T_ego_world, idx.quads_w.reshape(-1, 2))).reshape(-1, 4, 2)
    lo, hi = q.min(axis=1), q.max(axis=1)
    h, w = spec.shape
    vis = (hi[:, 0] >= 0) & (lo[:, 0] <= w - 1) & (hi[:, 1] >= 0) & (lo[:, 1] <= h - 1)
    for k in np.flatnonzero(vis):
        fill_convex_exact(mask, q[k], int(idx.quad_cls[k]))
    return mask


def fill_convex_exact(mask: np.ndarray, poly_px: np.ndarray, value: int) -> None:
    """Set ``mask`` pixels whose centre (integer u, v) lies inside the convex polygon (K, 2) (u, v)."""
    h, w = mask.shape
    u0 = max(int(np.ceil(poly_px[:, 0].min())), 0)
    u1 = min(int(np.floor(poly_px[:, 0].max())), w - 1)
    v0 = max(int(np.ceil(poly_px[:, 1].min())), 0)
    v1 = min(int(np.floor(poly_px[:, 1].max())), h - 1)
    if u1 < u0 or v1 < v0:
        return
    vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    inside = np.ones(uu.shape, bool)
    nxt = np.roll(poly_px, -1, axis=0)
    # orientation-independent half-plane test
    area = np.sum(poly_px[:, 0] * nxt[:, 1] - nxt[:, 0] * poly_px[:, 1])
    sgn = 1.0 if area > 0 else -1.0
    for a, b in zip(poly_px, nxt, strict=True):
        cross = (b[0] - a[0]) * (vv - a[1]) - (b[1] - a[1]) * (uu - a[0])
        inside &= sgn * cross >= 0
    mask[v0 : v1 + 1, u0 : u1 + 1][inside] = value


def vehicles_in_ego(vehicles: list[tuple[Vehicle, tuple[float, float, float]]], T_world_ego: np.ndarray,
                    max_range_m: float) -> list[GtVehicle]:
    """3D boxes in the ego frame of the vehicles within ``max_range_m`` of the ego origin."""
    T_ego_world = inv_T(T_world_ego)
    yaw_ego = np.arctan2(T_world_ego[1, 0], T_world_ego[0, 0])
    out = []
    for v, (x, y, yaw) in vehicles:
        c = _to_ego(T_ego_world, np.array([[x, y]]))[0]
        if np.hypot(*c) > max_range_m:
            continue
        l, w, h = v.size_m
        out.append(GtVehicle(v.track_id, [c[0], c[1], h / 2], [l, w, h],
                             float(np.angle(np.exp(1j * (yaw - yaw_ego)))), v.parked))
    return out


def facing_edge(v: GtVehicle, side: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The footprint edge of ``v`` facing the ego laterally: the one whose outward normal points most
    towards the ego's x axis. ``side`` +1 (car on the left, y > 0) / -1 (right); default: the side of
    the car's centre. Returns the edge's two ground corners (x, y) in ego metres."""
    fp = v.footprint_m()
    side = side if side is not None else (1 if v.center_m[1] >= 0 else -1)
    edges = [(fp[k], fp[(k + 1) % 4]) for k in range(4)]
    centre = fp.mean(axis=0)
    outward = [(e[0] + e[1]) / 2 - centre for e in edges]
    return edges[int(np.argmin([side * n[1] / max(np.linalg.norm(n), 1e-9) for n in outward]))]


def contact_point_m(v: GtVehicle) -> np.ndarray:
    """(2,) ego metres: the ground contact key point of a vehicle, the middle of its ego-facing
    footprint edge (the point the stationary-vehicle boundary line runs through)."""
    e = facing_edge(v)
    return (e[0] + e[1]) / 2


def box_contact_pixels(rig, boxes: VehicleBoxes, vehicles: list[GtVehicle]) -> np.ndarray:
    """(N, 2) float32 pixels: each box's contact key point projected into its camera (NaN when its
    track has no 3D box or the point is outside the camera's field of view)."""
    by_id = {v.track_id: v for v in vehicles}
    out = np.full((len(boxes), 2), np.nan, np.float32)
    for k in range(len(boxes)):
        v = by_id.get(int(boxes.track_id[k]))
        if v is None:
            continue
        p = contact_point_m(v)
        out[k] = rig[CAMERA_ORDER[int(boxes.camera[k])]].project_ego(np.array([[p[0], p[1], 0.0]]))[0]
    return out


def vehicle_boundary_lines(vehicles: list[GtVehicle], x_range_m: tuple[float, float],
                           max_lateral_m: float = BOUNDARY_MAX_LATERAL_M, footprint: EgoFootprint | None = None,
                           pad_m: float = BOUNDARY_PAD_M, row_tol_m: float = BOUNDARY_ROW_TOL_M) -> list[GtLine]:
    """The stationary-vehicle boundary lines (one per side with parked cars), in ego metres.

    The construction of :mod:`linemark.landmarks` (``BOUNDARY_*``) on the true key points, each parked
    car's :func:`contact_point_m` (the point its boxes carry as ``contact_uv`` and the network regresses):
    key points with ``x_range_m[0] - pad_m <= x <= x_range_m[1] + pad_m`` and
    ``half ego width < |y| <= max_lateral_m``, on the side of their ``y``; per side the closest and those
    within ``row_tol_m`` of it; the line at their mean ``y`` from the first key point ``- pad_m`` to the
    last ``+ pad_m``, clipped to ``x_range_m``. It is the line the fitting gives from perfect detections of
    those cars, so that ground truth and method share one definition (a car parked across the ego's path
    behind or ahead of it counts on the side its key point lies on, as it does for the fitting).
    """
    footprint = footprint or EgoFootprint()
    half_width = footprint.width_m / 2
    x_lo, x_hi = x_range_m
    keys = [contact_point_m(v) for v in vehicles if v.parked]
    out = []
    for side, vid in ((+1, VB_LEFT_ID), (-1, VB_RIGHT_ID)):
        mids = []
        for mid in keys:
            if (half_width < side * mid[1] <= max_lateral_m) and x_lo - pad_m <= mid[0] <= x_hi + pad_m:
                mids.append(mid)
        if not mids:
            continue
        m = np.array(mids)
        lat = side * m[:, 1]
        row = m[lat <= lat.min() + row_tol_m]
        y_line = float(row[:, 1].mean())
        x0, x1 = max(float(row[:, 0].min()) - pad_m, x_lo), min(float(row[:, 0].max()) + pad_m, x_hi)
        if x1 <= x0:
            continue
        out.append(GtLine(vid, LandmarkType.VEHICLE_BOUNDARY, [[x0, y_line], [x1, y_line]], False, "white", 0.0, "boundary"))
    return out


__all__ = ["MaskClass", "PaintIndex", "bev_mask", "box_contact_pixels", "contact_point_m", "facing_edge", "painted_lines", "vehicle_boundary_lines", "vehicles_in_ego", "fill_convex_exact"]

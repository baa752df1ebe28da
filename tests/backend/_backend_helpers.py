"""Synthetic line worlds for the backend tests."""

from __future__ import annotations

import numpy as np

from linemark.fitting.lines import FittedLine, to_detections
from linemark.geometry.bev import BevSpec
from linemark.geometry.transforms import se2_to_T
from linemark.landmarks import LandmarkType

SPEC = BevSpec()


def dets_from_ego(segments, spec=SPEC):
    """[(type, (x0, y0), (x1, y1)), ...] ego metres -> LineDetections."""
    lines = []
    for t, a, b in segments:
        pa, pb = spec.ego_to_bev_px(np.array([a, b], float))
        d = (pb - pa) / np.linalg.norm(pb - pa)
        lines.append(FittedLine(LandmarkType(t), pa, d, 0.0, float(np.linalg.norm(pb - pa))))
    return to_detections(lines, spec)


def world_to_ego(segments_world, T_world_ego):
    """Transform world segments into the ego frame of pose T_world_ego."""
    T = np.linalg.inv(T_world_ego)
    out = []
    for t, a, b in segments_world:
        pa = T @ np.array([a[0], a[1], 0, 1.0])
        pb = T @ np.array([b[0], b[1], 0, 1.0])
        out.append((t, tuple(pa[:2]), tuple(pb[:2])))
    return out


def visible(segments, half_len=8.0):
    """Clip segments (ego) to |x| <= half_len along x (the lines here run along x)."""
    out = []
    for t, a, b in segments:
        (x0, y0), (x1, y1) = a, b
        if x1 == x0:
            out.append((t, a, b))
            continue
        lo, hi = max(min(x0, x1), -half_len), min(max(x0, x1), half_len)
        if hi - lo < 1.0:
            continue
        def f(x, x0=x0, y0=y0, x1=x1, y1=y1):
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
        out.append((t, (lo, f(lo)), (hi, f(hi))))
    return out


def pose(x, y=0.0, yaw=0.0):
    return se2_to_T(x, y, yaw)

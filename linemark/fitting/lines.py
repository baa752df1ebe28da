"""A fitted straight line in BEV pixels and its conversion to :class:`~linemark.structures.LineDetections`.

Every fitting branch (Algorithm 1, the rotated variant, longitudinal parking lines, the vehicle
boundary) ends in a :class:`FittedLine`: a point and a unit direction in BEV pixels (u, v) plus the
visible extent as two signed distances along the direction. :func:`to_detections` turns a list of
them into the typed container, in both parametrisations (see ``docs/fitting.md``):

* BEV pixels, column as a function of row:  ``u = slope * (v - ref_row) + intercept``,
  ``ref_row = BevSpec.ego_v`` (the intercept is the line's column level with the ego origin);
* ego metres: ``y = tan(heading) * x + lateral`` (``lateral`` = y where the line crosses x = 0),
  ``heading`` = angle against the ego x axis in (-pi/2, pi/2].

Because ``u - ego_u = -y/m`` and ``v - ego_v = -x/m``: ``slope = tan(heading)`` and
``lateral = (ego_u - intercept) * m``. A line exactly perpendicular to the heading has no slope or
intercept in this form: they are NaN there, and ``heading`` / ``center_m`` / ``extent_m`` still hold it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType
from linemark.structures import LineDetections

_PERPENDICULAR_EPS = 1e-9


@dataclass(frozen=True)
class FittedLine:
    """``point_px`` (2,) (u, v) on the line, ``direction_px`` (2,) unit vector, visible extent
    ``[t0, t1]`` (pixels along the direction from ``point_px``), the number of support points and a score."""

    type: LandmarkType
    point_px: np.ndarray
    direction_px: np.ndarray
    t0: float
    t1: float
    n_points: int = 0
    score: float = 1.0

    @property
    def length_px(self) -> float:
        return float(self.t1 - self.t0)

    def endpoints_px(self) -> np.ndarray:
        """(2, 2) the two ends of the visible extent, (u, v)."""
        return self.point_px + np.array([[self.t0], [self.t1]]) * self.direction_px


def doubled_angle_sum(weights: list[float], angles_rad: list[float]) -> complex:
    """``np.sum(w * np.exp(2j * a))`` of the (N,) weights and angles (rad): the sum whose angle / 2 is their
    weighted mean angle mod pi (doubled angles make it sign-free). The terms in Python floats (a frame has a
    handful of lines: numpy's per-call cost would dominate; cos and sin are libm's, as numpy's complex exp),
    summed by numpy (its pairwise order), so the value is numpy's."""
    terms = [w * complex(math.cos(2 * a), math.sin(2 * a)) for w, a in zip(weights, angles_rad, strict=True)]
    return complex(np.array(terms, np.complex128).sum())


def fit_u_of_v(u: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Least squares ``u = a * v + c`` over (N,) points (N >= 2, >= 2 distinct rows) -> (a, c)."""
    v_mean, u_mean = float(v.mean()), float(u.mean())
    dv = v - v_mean
    denom = float(dv @ dv)
    a = float(dv @ (u - u_mean)) / denom if denom > 0 else 0.0
    return a, u_mean - a * v_mean


def line_from_u_of_v(a: float, c: float, v_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """The line ``u = a v + c`` as (point at row ``v_ref``, unit direction pointing to smaller v)."""
    d = np.array([-a, -1.0]) / np.hypot(a, 1.0)
    return np.array([a * v_ref + c, v_ref]), d


def extent_along(point: np.ndarray, direction: np.ndarray, pts_uv: np.ndarray,
                 tol_px: float) -> tuple[float, float, int]:
    """Visible extent of a line: min/max position along it of the (N, 2) points within ``tol_px``."""
    rel = pts_uv - point
    t = rel @ direction
    dist = np.abs(rel[:, 0] * direction[1] - rel[:, 1] * direction[0])
    near = dist <= tol_px
    if not np.any(near):
        return 0.0, 0.0, 0
    return float(t[near].min()), float(t[near].max()), int(near.sum())


def to_detections(lines: list[FittedLine], spec: BevSpec) -> LineDetections:
    """List of :class:`FittedLine` (BEV px at ``spec``) -> :class:`LineDetections` (raw: sigma NaN)."""
    if not lines:
        return LineDetections.empty()
    return detections_from_lines(
        [int(ln.type) for ln in lines], [(float(ln.point_px[0]), float(ln.point_px[1])) for ln in lines],
        [(float(ln.direction_px[0]), float(ln.direction_px[1])) for ln in lines],
        [(float(ln.t0), float(ln.t1)) for ln in lines], spec, score=[ln.score for ln in lines])


def detections_from_lines(types: list[int], points: list[tuple[float, float]], directions: list[tuple[float, float]],
                          extents: list[tuple[float, float]], spec: BevSpec, **extra) -> LineDetections:
    """:func:`to_detections` of N lines given as plain floats: point (u, v) and unit direction (du, dv) in
    BEV px, extent (t0, t1) along the direction; ``extra``: further :class:`LineDetections` fields
    (``score``, ``sigma``, ``track_id``, ``accepted``). Scalar math per line (a frame has a handful of
    lines: numpy's per-call cost would dominate), the same formulas as the module docstring."""
    m, eu, ev = spec.m_per_px, spec.ego_u, spec.ego_v
    half_pi = math.pi / 2
    nan = float("nan")
    rows = []
    for (pu, pv), (du, dv), (t0, t1) in zip(points, directions, extents, strict=True):
        # ego direction (dx, dy) = (-dv, -du) * m; fold to heading in (-pi/2, pi/2]
        h = math.atan2(-du, -dv)
        if h > half_pi:
            h -= math.pi
        if h <= -half_pi:
            h += math.pi
        if abs(dv) < _PERPENDICULAR_EPS:
            a = c = nan
        else:
            a = du / dv
            c = pu + (ev - pv) * a
        # the ends (endpoints_px) in ego metres (bev_px_to_ego: x = (ego_v - v) m, y = (ego_u - u) m)
        u0, v0, u1, v1 = pu + t0 * du, pv + t0 * dv, pu + t1 * du, pv + t1 * dv
        x0, y0, x1, y1 = (ev - v0) * m, (eu - u0) * m, (ev - v1) * m, (eu - u1) * m
        rows.append((a, c, (eu - c) * m, h, (x0 + x1) / 2, (y0 + y1) / 2, x0, y0, x1, y1))
    # one (N, 10) array, the fields are views of its columns (of the container's dtypes and shapes: no
    # validation)
    f = np.array(rows, np.float64).reshape(len(rows), 10)
    return LineDetections.from_arrays(
        np.array(types, np.int8).reshape(len(rows)), f[:, 0], f[:, 1], f[:, 2], f[:, 3], f[:, 4:6],
        f[:, 6:].reshape(-1, 2, 2), **extra)

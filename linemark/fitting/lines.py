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
    m = spec.m_per_px
    pts = np.array([ln.point_px for ln in lines], np.float64)
    dirs = np.array([ln.direction_px for ln in lines], np.float64)
    # ego direction (dx, dy) = (-dv, -du) * m; fold to heading in (-pi/2, pi/2]
    heading = np.arctan2(-dirs[:, 0], -dirs[:, 1])
    heading = np.where(heading > np.pi / 2, heading - np.pi, heading)
    heading = np.where(heading <= -np.pi / 2, heading + np.pi, heading)
    du, dv = dirs[:, 0], dirs[:, 1]
    perpendicular = np.abs(dv) < _PERPENDICULAR_EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(perpendicular, np.nan, du / dv)
        intercept = np.where(perpendicular, np.nan, pts[:, 0] + (spec.ego_v - pts[:, 1]) * slope)
    lateral = (spec.ego_u - intercept) * m
    ends_px = np.array([ln.endpoints_px() for ln in lines])                  # (N, 2, 2) (u, v)
    ends_m = spec.bev_px_to_ego(ends_px.reshape(-1, 2))[:, :2].reshape(-1, 2, 2)
    center = ends_m.mean(axis=1)
    return LineDetections(
        type=np.array([int(ln.type) for ln in lines]), slope_px_per_px=slope, intercept_px=intercept,
        lateral_m=lateral, heading_rad=heading, center_m=center, extent_m=ends_m,
        score=np.array([ln.score for ln in lines]),
    )

"""Solid lines are split where their paint stops: one fitted line per painted piece.

Algorithm 1 and the longitudinal traversal fit one line through every mask pixel of a collinear group, so
two pieces of one row of slot-entrance lines 7 m apart (a gap in the row), or two unrelated blobs a
network painted far apart, come out as one line whose visible extent spans the empty stretch between
them. For the solid types (parking and median lines) the pixels of the class mask within
``extent_tolerance_px`` of each fitted line are projected onto it; where consecutive projections are more
than ``split_gap_m`` apart, the line is cut, and each piece is refitted to its own pixels (centroid and
principal axis). A line without such a gap is returned unchanged. Lane lines are dashed by design and are
never split. The gap (3 m by default) is wider than a parked car, so paint hidden by one car (a gap in the
mask, not in the landmark) does not split a line.
"""

from __future__ import annotations

import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine
from linemark.landmarks import LandmarkType

SOLID_TYPES = (LandmarkType.PARKING, LandmarkType.MEDIAN)


def split_at_gaps(lines: list[FittedLine], labels: np.ndarray, cfg: FittingConfig, m_per_px: float) -> list[FittedLine]:
    """``lines`` fitted on the class-id mask ``labels`` (H, W) -> the same lines, solid ones cut at their gaps."""
    if cfg.split_gap_m <= 0 or not lines:
        return lines
    gap_px = cfg.split_gap_m / m_per_px
    tol = cfg.extent_tolerance_px
    pixels: dict[int, np.ndarray] = {}
    out: list[FittedLine] = []
    for ln in lines:
        if ln.type not in SOLID_TYPES or ln.length_px <= gap_px:
            out.append(ln)
            continue
        cls = int(ln.type.mask_class)
        if cls not in pixels:
            v, u = np.nonzero(labels == cls)
            pixels[cls] = np.stack([u, v], axis=1).astype(np.float64)
        pts = pixels[cls]
        rel = pts - ln.point_px
        t = rel @ ln.direction_px
        d = rel @ np.array([-ln.direction_px[1], ln.direction_px[0]])
        near = (np.abs(d) <= tol) & (t >= ln.t0 - tol) & (t <= ln.t1 + tol)
        if np.count_nonzero(near) < 2:
            out.append(ln)
            continue
        order = np.argsort(t[near], kind="stable")
        ts = t[near][order]
        cuts = np.flatnonzero(np.diff(ts) > gap_px)
        if len(cuts) == 0:
            out.append(ln)
            continue
        piece_pts = pts[near][order]
        for seg in np.split(np.arange(len(ts)), cuts + 1):
            if len(seg) >= 2:
                out.append(_refit(ln, piece_pts[seg]))
    return out


def _refit(ln: FittedLine, pts: np.ndarray) -> FittedLine:
    """The line through ``pts`` (N, 2) (u, v): centroid and principal axis, oriented like ``ln``."""
    c = pts.mean(axis=0)
    q = pts - c
    w, vec = np.linalg.eigh(q.T @ q)
    d = vec[:, int(np.argmax(w))]
    if d @ ln.direction_px < 0:
        d = -d
    t = q @ d
    return FittedLine(ln.type, c, d, float(t.min()), float(t.max()), len(pts), ln.score)

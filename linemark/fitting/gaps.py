"""Solid lines are split where their paint stops: one fitted line per painted piece.

Algorithm 1 and the longitudinal traversal fit one line through every mask pixel of a collinear group, so
two pieces of one row of slot-entrance lines 7 m apart (a gap in the row), or two unrelated blobs a
network painted far apart, come out as one line whose visible extent spans the empty stretch between
them. For the solid types (parking and median lines) the pixels of the class mask within
``extent_tolerance_px`` of each fitted line are projected onto it; where consecutive projections are more
than ``split_gap_m`` apart, the line is cut, and each piece is refitted to its own pixels (centroid and
principal axis); a piece that lies on another line of its type is dropped. A line without such a gap is
returned unchanged. Lane lines are dashed by design and are
never split. The gap (3 m by default) is wider than a parked car, so paint hidden by one car (a gap in the
mask, not in the landmark) does not split a line.
"""

from __future__ import annotations

import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine
from linemark.landmarks import LandmarkType

SOLID_TYPES = (LandmarkType.PARKING, LandmarkType.MEDIAN)


def split_at_gaps(lines: list[FittedLine], labels: np.ndarray, cfg: FittingConfig, m_per_px: float,
                  keep=None) -> list[FittedLine]:
    """``lines`` fitted on the class-id mask ``labels`` (H, W) -> the same lines, solid ones cut at their
    gaps; ``keep`` (a line -> bool, e.g. its minimum length) filters the lines before duplicates are
    dropped, so that a fragment never wins over the whole line it duplicates."""
    keep = keep or (lambda ln: True)
    if cfg.split_gap_m <= 0 or not lines:
        return [ln for ln in lines if keep(ln)]
    gap_px = cfg.split_gap_m / m_per_px
    tol = cfg.extent_tolerance_px
    pixels: dict[int, np.ndarray] = {}
    out: list[FittedLine] = []
    pieces: list[int] = []           # indices into ``out`` of cut pieces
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
                piece = _refit(ln, piece_pts[seg])
                # once more on the pixels within half the band of the refitted line: the band around the
                # original line can hold the edge of a neighbour (a double line 9 px apart)
                rel = piece_pts[seg] - piece.point_px
                close = np.abs(rel @ np.array([-piece.direction_px[1], piece.direction_px[0]])) <= tol / 2
                if np.count_nonzero(close) >= 2:
                    piece = _refit(ln, piece_pts[seg][close])
                pieces.append(len(out))
                out.append(piece)
    kept = [k for k in range(len(out)) if keep(out[k])]
    piece_set = set(pieces)
    return _drop_duplicates([out[k] for k in kept], {n for n, k in enumerate(kept) if k in piece_set}, tol)


def _drop_duplicates(lines: list[FittedLine], pieces: set[int], tol: float) -> list[FittedLine]:
    """Of two lines of a type, at least one of them a cut piece, that run along each other (within ``tol``
    px across over at least half the shorter one's length), drop the one with fewer pixels: a line fitted
    over a double stretch (a double median line) and one through the single stretch beyond it both give
    a piece there, and a later pass of the fit may have found a short line on the same paint."""
    keep = [True] * len(lines)
    order = sorted(range(len(lines)), key=lambda k: lines[k].n_points)
    for i in order:
        a = lines[i]
        ends = a.endpoints_px()
        for j, b in enumerate(lines):
            if j == i or not keep[j] or b.type != a.type or (i not in pieces and j not in pieces):
                continue
            if b.n_points < a.n_points:
                continue
            normal = np.array([-b.direction_px[1], b.direction_px[0]])
            t = (ends - b.point_px) @ b.direction_px
            lo, hi = max(min(t), b.t0), min(max(t), b.t1)
            if hi - lo < 0.5 * min(a.length_px, b.length_px) or t[1] == t[0]:
                continue
            # a's distance from b at the two ends of their common stretch
            frac = (np.array([lo, hi]) - t[0]) / (t[1] - t[0])
            pts = ends[0] + frac[:, None] * (ends[1] - ends[0])
            if np.all(np.abs((pts - b.point_px) @ normal) <= tol):
                keep[i] = False
                break
    return [ln for ln, k in zip(lines, keep, strict=True) if k]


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

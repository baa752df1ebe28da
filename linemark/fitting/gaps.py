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

import math

import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine
from linemark.landmarks import LandmarkType

SOLID_TYPES = (LandmarkType.PARKING, LandmarkType.MEDIAN)


def split_at_gaps(lines: list[FittedLine], labels: np.ndarray, cfg: FittingConfig, m_per_px: float,
                  keep=None, class_masks: dict[int, np.ndarray] | None = None, cut: bool = True) -> list[FittedLine]:
    """``lines`` fitted on the class-id mask ``labels`` (H, W) -> the same lines, solid ones cut at their
    gaps; ``keep`` (a line -> bool, e.g. its minimum length) filters the lines before duplicates are
    dropped, so that a fragment never wins over the whole line it duplicates; ``class_masks``: class id ->
    ``labels == id`` where the caller has it already; ``cut`` False (or ``split_gap_m`` 0): only ``keep``.

    A line is first sampled along its band (:func:`_have_gaps`): only a line with a gap is cut, from the class
    pixels of its band (so a frame without gaps costs a few hundred look-ups per solid line)."""
    keep = keep or (lambda ln: True)
    if not cut or cfg.split_gap_m <= 0 or not lines:
        return [ln for ln in lines if keep(ln)]
    gap_px = cfg.split_gap_m / m_per_px
    tol = cfg.extent_tolerance_px
    masks: dict[int, np.ndarray] = dict(class_masks or {})
    # the lines that may hold a gap (solid, longer than the gap), sampled all at once per class mask
    candidates: dict[int, list[int]] = {}
    for k, ln in enumerate(lines):
        if ln.type in SOLID_TYPES and ln.length_px > gap_px:
            candidates.setdefault(int(ln.type.mask_class), []).append(k)
    gapped: set[int] = set()
    for cls, ks in candidates.items():
        if cls not in masks:
            masks[cls] = labels == cls
        gapped.update(k for k, g in zip(ks, _have_gaps(masks[cls], [lines[k] for k in ks], tol, gap_px), strict=True) if g)
    out: list[FittedLine] = []
    pieces: list[int] = []           # indices into ``out`` of cut pieces
    for k, ln in enumerate(lines):
        if k not in gapped:
            out.append(ln)
            continue
        cls = int(ln.type.mask_class)
        pts = _band_pixels(masks[cls], ln, tol)
        rel = pts - ln.point_px
        t = rel @ ln.direction_px
        order = np.argsort(t, kind="stable")
        ts = t[order]
        cuts = np.flatnonzero(np.diff(ts) > gap_px)
        if len(ts) < 2 or len(cuts) == 0:
            out.append(ln)
            continue
        piece_pts = pts[order]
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
    if not pieces:                   # nothing was cut: no piece can duplicate anything
        return [out[k] for k in kept]
    piece_set = set(pieces)
    return _drop_duplicates([out[k] for k in kept], {n for n, k in enumerate(kept) if k in piece_set}, tol)


_GAP_STEP_PX = 3.0  # sampling step along a line (paint is >= 3 px wide)


def _have_gaps(mask: np.ndarray, lines: list[FittedLine], tol: float, gap_px: float) -> list[bool]:
    """Per line of ``lines``: whether its band (``tol`` px either side) holds no pixel of ``mask`` over more
    than ``gap_px`` along the line, between pixels that it holds (sampled every 3 px along, at the centre
    and half the band either side: paint is >= 3 px wide); all lines sampled in one pass."""
    h, w = mask.shape
    step = _GAP_STEP_PX
    t_each = [np.arange(ln.t0 - tol, ln.t1 + tol + step, step) for ln in lines]
    line_of = np.repeat(np.arange(len(lines)), [len(t) for t in t_each])
    ts = np.concatenate(t_each)
    d = np.array([ln.direction_px for ln in lines])[line_of]
    p = np.array([ln.point_px for ln in lines])[line_of]
    offs = np.array([-0.5 * tol, 0.0, 0.5 * tol])
    u = (p[:, :1] + ts[:, None] * d[:, :1] + offs[None, :] * -d[:, 1:] + 0.5).astype(np.intp)
    v = (p[:, 1:] + ts[:, None] * d[:, 1:] + offs[None, :] * d[:, :1] + 0.5).astype(np.intp)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    hit = np.zeros(u.shape, bool)
    hit[inside] = mask[v[inside], u[inside]]
    occ = np.flatnonzero(hit.any(axis=1))
    lid = line_of[occ]
    # consecutive occupied samples of one line further apart than the gap
    big = (np.diff(occ) * step > gap_px) & (lid[1:] == lid[:-1])
    out = np.zeros(len(lines), bool)
    out[lid[1:][big]] = True
    return out.tolist()


def _band_pixels(mask: np.ndarray, ln: FittedLine, tol: float) -> np.ndarray:
    """(N, 2) (u, v) pixels of ``mask`` within ``tol`` px across ``ln`` and its extent (+- tol), from the
    bounding box of the band only."""
    h, w = mask.shape
    ends = ln.endpoints_px()
    lo = np.maximum(np.floor(ends.min(axis=0) - tol - 1), 0).astype(int)
    hi = np.minimum(np.ceil(ends.max(axis=0) + tol + 2), [w, h]).astype(int)
    v, u = np.nonzero(mask[lo[1]:hi[1], lo[0]:hi[0]])
    pts = np.stack([u + lo[0], v + lo[1]], axis=1).astype(np.float64)
    rel = pts - ln.point_px
    t = rel @ ln.direction_px
    d = rel @ np.array([-ln.direction_px[1], ln.direction_px[0]])
    return pts[(np.abs(d) <= tol) & (t >= ln.t0 - tol) & (t <= ln.t1 + tol)]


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
    """The line through ``pts`` (N, 2) (u, v): centroid and principal axis (the major eigenvector of the
    2 x 2 scatter in closed form; exactly axis-aligned when the scatter is: pixel bands are then cut
    on exact half-integers, as with an eigen-solver), oriented like ``ln``."""
    c = pts.mean(axis=0)
    q = pts - c
    (suu, suv), (_, svv) = (q.T @ q).tolist()
    if suv == 0.0:
        d = np.array([1.0, 0.0]) if suu >= svv else np.array([0.0, 1.0])
    else:
        lam = 0.5 * (suu + svv) + math.hypot(0.5 * (suu - svv), suv)
        e = (lam - svv, suv) if suu >= svv else (suv, lam - suu)
        nrm = math.hypot(*e)
        d = np.array([e[0] / nrm, e[1] / nrm])
    if d @ ln.direction_px < 0:
        d = -d
    t = q @ d
    return FittedLine(ln.type, c, d, float(t.min()), float(t.max()), len(pts), ln.score)

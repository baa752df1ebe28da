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

import bisect
import itertools
import math

import cv2
import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine
from linemark.landmarks import LandmarkType

SOLID_TYPES = (LandmarkType.PARKING, LandmarkType.MEDIAN)


def split_at_gaps(lines: list[FittedLine], labels: np.ndarray, cfg: FittingConfig, m_per_px: float,
                  keep=None, cut: bool = True) -> list[FittedLine]:
    """``lines`` fitted on the class-id mask ``labels`` (H, W) -> the same lines, solid ones cut at their
    gaps; ``keep`` (a line -> bool, e.g. its minimum length) filters the lines before duplicates are
    dropped, so that a fragment never wins over the whole line it duplicates; ``cut`` False (or
    ``split_gap_m`` 0): only ``keep``.

    A line is first sampled along its band (:func:`_have_gaps`): only a line with a gap is cut, from the class
    pixels of its band (so a frame without gaps costs a few hundred look-ups per solid line). Both read
    ``labels`` where they look (no whole class mask is made)."""
    keep = keep or (lambda ln: True)
    if not cut or cfg.split_gap_m <= 0 or not lines:
        return [ln for ln in lines if keep(ln)]
    gap_px = cfg.split_gap_m / m_per_px
    tol = cfg.extent_tolerance_px
    # the lines that may hold a gap (solid, longer than the gap), sampled all at once per class
    candidates: dict[int, list[int]] = {}
    for k, ln in enumerate(lines):
        if ln.type in SOLID_TYPES and ln.length_px > gap_px:
            candidates.setdefault(int(ln.type.mask_class), []).append(k)
    gapped: set[int] = set()
    for cls, ks in candidates.items():
        gapped.update(k for k, g in zip(ks, _have_gaps(labels, cls, [lines[k] for k in ks], tol, gap_px), strict=True) if g)
    out: list[FittedLine] = []
    pieces: list[int] = []           # indices into ``out`` of cut pieces
    for k, ln in enumerate(lines):
        cut_pieces = _cut(labels, int(ln.type.mask_class), ln, tol, gap_px) if k in gapped else None
        if cut_pieces is None:
            out.append(ln)
            continue
        for piece in cut_pieces:
            pieces.append(len(out))
            out.append(piece)
    kept = [k for k in range(len(out)) if keep(out[k])]
    if not pieces:                   # nothing was cut: no piece can duplicate anything
        return [out[k] for k in kept]
    piece_set = set(pieces)
    return _drop_duplicates([out[k] for k in kept], {n for n, k in enumerate(kept) if k in piece_set}, tol)


def extend_to_paint(ln: FittedLine, labels: np.ndarray, tol: float, reach_px: float, max_gap_px: float) -> FittedLine:
    """``ln`` with its visible extent grown, at either end, over the pixels of its class in its band (``tol`` px
    across) up to ``reach_px`` (+ ``tol``) beyond that end, for as long as consecutive ones are at most ``max_gap_px`` apart
    along it; the line itself (point, direction, pixel count) is unchanged.

    For the longitudinal parking lines: their extent is where the traversal kept runs of ``parking_min_run_m``,
    and a line painted with a wavy or ragged edge (a network's, seen far off in the BEV) keeps such runs over
    only part of its length, so a 3 m entrance line could come out shorter than ``min_solid_length_m`` and be
    dropped. The paint beside the fitted line is its visible extent, as the oriented fit reads it for the other
    types (``extent_tolerance_px``)."""
    wide = FittedLine(ln.type, ln.point_px, ln.direction_px, ln.t0 - reach_px, ln.t1 + reach_px, ln.n_points, ln.score)
    _, _, t = _band_pixels(labels, int(ln.type.mask_class), wide, tol)
    if len(t) == 0:
        return ln
    cur = float(ln.t0)                   # from each end of the fitted extent outwards, while the gaps stay small
    for x in np.sort(t[t < ln.t0])[::-1].tolist():
        if cur - x > max_gap_px:
            break
        cur = x
    t0 = cur
    cur = float(ln.t1)
    for x in np.sort(t[t > ln.t1]).tolist():
        if x - cur > max_gap_px:
            break
        cur = x
    t1 = cur
    if t0 == ln.t0 and t1 == ln.t1:
        return ln
    return FittedLine(ln.type, ln.point_px, ln.direction_px, t0, t1, ln.n_points, ln.score)


def _cut(labels: np.ndarray, cls: int, ln: FittedLine, tol: float, gap_px: float) -> list[FittedLine] | None:
    """The pieces of ``ln`` (a line with a gap, :func:`_have_gaps`): the pixels of class ``cls`` of
    ``labels`` (H, W) in its band sorted
    along it, cut where consecutive ones are more than ``gap_px`` apart; each piece of >= 2 pixels is
    refitted to its pixels (:func:`_principal_line`), then once more to those within half the band of that
    fit (the band around the original line can hold the edge of a neighbour, a double line 9 px apart)
    where >= 2 remain. None when there is nothing to cut.

    The pixels are grouped by piece, so every per-piece sum is one ``reduceat`` over all of them (the
    pixel moments as exact integers); the few per-piece numbers are then Python floats."""
    u, v, t = _band_pixels(labels, cls, ln, tol)
    if len(t) < 2:
        return None
    du, dv = ln.direction_px.tolist()
    ts = np.sort(t)
    gaps = (ts[1:] - ts[:-1] > gap_px).nonzero()[0]
    if len(gaps) == 0:
        return None
    bounds = np.concatenate(([0], gaps + 1, [len(ts)]))
    sizes = bounds[1:] - bounds[:-1]
    if not (sizes >= 2).any():
        return []
    # every stretch between two cuts is a segment; those of one pixel give no line and are dropped at the end.
    # The pixels are grouped by segment (a segment's first t is where it starts), not sorted along the line:
    # every per-segment number below is an exact integer sum, a count, a min or a max, independent of
    # the order within a segment (sorting the values alone and the small segment ids is the cheaper sort)
    # (per-piece values are spread to its pixels with ``repeat(sizes)``: the pixels are grouped by piece in order)
    order = ts[gaps + 1].searchsorted(t, side="right").argsort(kind="stable")
    u, v = u[order], v[order]
    starts = bounds[:-1]
    # (the per-pixel arrays are contiguous rows, (6, N) and (4, N): numpy is slow on narrow (N, k) columns)
    moments = np.array([np.ones(len(u), u.dtype), u, v, u * u, v * v, u * v])      # (6, N) int64
    first = [_principal_line(m, like=(du, dv)) for m in np.add.reduceat(moments, starts, axis=1).T.tolist()]
    # once more on the pixels within half the band of each piece's line: (cu, cv, du, dv) per pixel
    cu, cv, lu, lv = np.array([(*c, *d) for c, d in first]).T.repeat(sizes, axis=1)
    ru, rv = u - cu, v - cv
    close = np.abs(rv * lu - ru * lv) <= tol / 2
    close_sums = np.add.reduceat(moments * close, starts, axis=1).T.tolist()
    final = [_principal_line(m2, like=(du, dv)) if m2[0] >= 2 else f for m2, f in zip(close_sums, first, strict=True)]
    again = np.array([m2[0] >= 2 for m2 in close_sums])
    use = np.where(again.repeat(sizes), close, True)
    c = np.array([c for c, _ in final])
    d = np.array([d for _, d in final])
    cu, cv, lu, lv = np.concatenate([c, d], axis=1).T.repeat(sizes, axis=1)
    t = (u - cu) * lu + (v - cv) * lv
    t0 = np.minimum.reduceat(np.where(use, t, np.inf), starts).tolist()
    t1 = np.maximum.reduceat(np.where(use, t, -np.inf), starts).tolist()
    n = np.add.reduceat(use, starts).tolist()
    return [FittedLine(ln.type, c[k], d[k], t0[k], t1[k], int(n[k]), ln.score)
            for k in (sizes >= 2).nonzero()[0].tolist()]


def _principal_line(m: list[int], like: tuple[float, float]) -> tuple[tuple[float, float], tuple[float, float]]:
    """The line through a set of integer pixels from its moments ``m`` = [n, S_u, S_v, S_uu, S_vv, S_uv]
    (Python ints): centroid (u, v) and principal axis (the major eigenvector of the 2 x 2 scatter in closed
    form, oriented like ``like``). From the integer sums ``n S_uv - S_u S_v`` etc. the scatter is exact, so
    it is decided exactly when it is axis-aligned; the axis is then exactly (1, 0) or (0, 1), and pixel bands
    are cut on exact half-integers."""
    n, su, sv, suu, svv, suv = m
    a, b, x = n * suu - su * su, n * svv - sv * sv, n * suv - su * sv      # n x the central moments, exact
    if x == 0:
        d = (1.0, 0.0) if a >= b else (0.0, 1.0)
    else:
        a, b, x = float(a), float(b), float(x)
        lam = 0.5 * (a + b) + math.hypot(0.5 * (a - b), x)
        e = (lam - b, x) if a >= b else (x, lam - a)
        nrm = math.hypot(*e)
        d = (e[0] / nrm, e[1] / nrm)
    if d[0] * like[0] + d[1] * like[1] < 0:
        d = (-d[0], -d[1])
    return (su / n, sv / n), d


_GAP_STEP_PX = 3.0  # sampling step along a line (paint is >= 3 px wide)


def _have_gaps(labels: np.ndarray, cls: int, lines: list[FittedLine], tol: float, gap_px: float) -> list[bool]:
    """Per line of ``lines``: whether its band (``tol`` px either side) holds no pixel of class ``cls`` of
    ``labels`` (H, W) over more than ``gap_px`` along the line, between pixels that it holds (sampled every
    3 px along, at the centre and half the band either side: paint is >= 3 px wide); all lines sampled in
    one pass.

    The M samples of all lines are the columns of contiguous (3, M) arrays (one row per offset; each
    coordinate ``p + t d + offset n + 0.5``, truncated), looked up in the flattened ``labels`` with one
    ``take``: a frame has one or two such lines, and numpy's cost on strided (M, 3, 2) views and on
    reductions over short axes was most of the time."""
    h, w = labels.shape
    step = _GAP_STEP_PX
    t_each = [np.arange(ln.t0 - tol, ln.t1 + tol + step, step) for ln in lines]
    sizes = [len(t) for t in t_each]
    ts = np.concatenate(t_each)
    # each sample's line: point (u, v), direction (du, dv) and normal (-dv, du), (2, M) each
    p, d, nrm = np.array([(pt, (du, dv), (-dv, du)) for pt, (du, dv)
                          in ((ln.point_px.tolist(), ln.direction_px.tolist()) for ln in lines)
                          ]).transpose(1, 2, 0).repeat(sizes, axis=2)
    offs = np.array([[-0.5 * tol], [0.0], [0.5 * tol]])
    u, v = ((p + ts * d)[:, None] + offs * nrm[:, None] + 0.5).astype(np.intp)      # (3, M) each
    inside = (u.view(np.uintp) < w) & (v.view(np.uintp) < h)             # (negative: huge unsigned)
    # (a sample outside reads some pixel, "clip": it is not a hit anyway)
    hit = (labels.take(v * w + u, mode="clip") == cls) & inside                 # (take: of the flat labels)
    occ = (hit[0] | hit[1] | hit[2]).nonzero()[0]
    # consecutive occupied samples of one line further apart than the gap (line k's samples are the
    # ones before its end ends[k], from the previous line's end)
    ends = list(itertools.accumulate(sizes))
    out = [False] * len(lines)
    for j in ((occ[1:] - occ[:-1]) * step > gap_px).nonzero()[0].tolist():
        a, b = int(occ[j]), int(occ[j + 1])
        k = bisect.bisect_right(ends, a)
        if b < ends[k]:
            out[k] = True
    return out


def _band_pixels(labels: np.ndarray, cls: int, ln: FittedLine, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels of class ``cls`` of ``labels`` (H, W) within ``tol`` px across ``ln`` and its extent
    (+- tol), from the bounding box of the band only, in row-major order: (N,) int columns u, (N,) int rows
    v and (N,) float their position t along the line from ``ln.point_px``."""
    h, w = labels.shape
    (pu, pv), (du, dv) = ln.point_px.tolist(), ln.direction_px.tolist()
    # the ends of the extent (as endpoints_px() computes them) and the band's bounding box, in Python floats
    t0, t1 = float(ln.t0), float(ln.t1)
    u0, v0, u1, v1 = pu + t0 * du, pv + t0 * dv, pu + t1 * du, pv + t1 * dv
    found = None
    if math.isfinite(u0 + v0 + u1 + v1):    # (else no pixel is within the band: its t would be NaN)
        lo_u, lo_v = max(math.floor(min(u0, u1) - tol - 1), 0), max(math.floor(min(v0, v1) - tol - 1), 0)
        hi_u, hi_v = min(math.ceil(max(u0, u1) + tol + 2), w), min(math.ceil(max(v0, v1) + tol + 2), h)
        crop = labels[lo_v:hi_v, lo_u:hi_u] == cls
        found = cv2.findNonZero(crop.view(np.uint8)) if crop.size else None    # (row-major, as np.nonzero; faster)
    if found is None:
        e = np.zeros(0, np.int64)
        return e, e, np.zeros(0)
    u, v = found.reshape(-1, 2).T.astype(np.int64)     # (contiguous rows: numpy is slow on (N, 2) columns)
    u += lo_u
    v += lo_v
    ru, rv = u - pu, v - pv
    t = ru * du + rv * dv
    sel = (np.abs(rv * du - ru * dv) <= tol) & (t >= ln.t0 - tol) & (t <= ln.t1 + tol)
    return u[sel], v[sel], t[sel]


def _drop_duplicates(lines: list[FittedLine], pieces: set[int], tol: float) -> list[FittedLine]:
    """Of two lines of a type, at least one of them a cut piece, that run along each other (within ``tol``
    px across over at least half the shorter one's length), drop the one with fewer pixels: a line fitted
    over a double stretch (a double median line) and one through the single stretch beyond it both give
    a piece there, and a later pass of the fit may have found a short line on the same paint."""
    keep = [True] * len(lines)
    order = sorted(range(len(lines)), key=lambda k: lines[k].n_points)
    for i in order:
        a = lines[i]
        for j, b in enumerate(lines):
            if j == i or not keep[j] or b.type != a.type or (i not in pieces and j not in pieces):
                continue
            if b.n_points < a.n_points:
                continue
            if runs_along(a, b, tol):
                keep[i] = False
                break
    return [ln for ln, k in zip(lines, keep, strict=True) if k]


def runs_along(a: FittedLine, b: FittedLine, tol: float) -> bool:
    """Whether ``a`` lies within ``tol`` px across ``b`` at both ends of their common stretch, and that stretch
    (along ``b``, within its extent) is at least half the shorter one's length. (Scalar math: a frame compares a
    handful of pairs, and numpy's per-call cost on 2-vectors was most of the time.)"""
    (pu, pv), (du, dv) = a.point_px.tolist(), a.direction_px.tolist()
    (qu, qv), (eu, ev) = b.point_px.tolist(), b.direction_px.tolist()
    at0, at1, bt0, bt1 = float(a.t0), float(a.t1), float(b.t0), float(b.t1)
    # a's two ends (endpoints_px), relative to b's point, and their positions along b
    e0u, e0v, e1u, e1v = pu + at0 * du - qu, pv + at0 * dv - qv, pu + at1 * du - qu, pv + at1 * dv - qv
    ta, tb = e0u * eu + e0v * ev, e1u * eu + e1v * ev
    lo, hi = max(min(ta, tb), bt0), min(max(ta, tb), bt1)
    if hi - lo < 0.5 * min(at1 - at0, bt1 - bt0) or tb == ta:
        return False
    # a's distance from b at the two ends of their common stretch (b's normal (-ev, eu))
    for x in (lo, hi):
        f = (x - ta) / (tb - ta)
        if not abs((e0u + f * (e1u - e0u)) * -ev + (e0v + f * (e1v - e0v)) * eu) <= tol:
            return False
    return True

"""Measurements on stitched real-data BEVs, shared by the real-data tests (and handy from a shell).

* :func:`edge_positions`: sub-pixel position of a straight step edge (calibration cloth border) along
  rows or columns of a grey image.
* :func:`line_centres` + :func:`line_fit_rms`: centre line of a painted stripe (bright on dark) per row,
  and the RMS residual of a straight-line fit through those centres.
"""

from __future__ import annotations

import numpy as np


def _subpixel_peak(profile: np.ndarray) -> float:
    i = int(np.argmax(profile))
    if 0 < i < len(profile) - 1:
        a, b, c = profile[i - 1], profile[i], profile[i + 1]
        den = a - 2 * b + c
        if den != 0:
            return i + 0.5 * (a - c) / den
    return float(i)


def edge_positions(gray: np.ndarray, expected: float, along: str, span: tuple[int, int],
                   bright_side: int, search: int = 6) -> np.ndarray:
    """Positions of the strongest step edge near ``expected`` for every row (``along='v'``, an edge
    at constant u) or column (``along='u'``, an edge at constant v) in ``span``; the brighter side is
    towards lower (``bright_side=-1``) or higher (+1) coordinates, or either (0). A step between pixel k-1 and k is
    reported as k - 0.5 (pixel-centre coordinates)."""
    g = gray.astype(np.float64)
    c = int(np.floor(expected + 0.5))  # the first pixel after the nominal edge
    out = []
    for k in range(*span):
        prof = g[k, c - search - 1: c + search + 1] if along == "v" else g[c - search - 1: c + search + 1, k]
        d = np.diff(prof)  # d[i]: step between pixel c-search-1+i and c-search+i
        grad = bright_side * d if bright_side else np.abs(d)
        out.append(c - search + _subpixel_peak(grad) - 0.5)
    return np.asarray(out)


def line_centres(gray: np.ndarray, u_range: tuple[int, int], rows: range, min_contrast: float = 25.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Centre (u) of the brightest stripe within columns ``u_range`` for each row in ``rows``:
    the intensity-weighted centroid of the pixels above the half-maximum around the peak. Rows where
    the stripe is not ``min_contrast`` brighter than the median are skipped. Returns (v, u) arrays."""
    vs, us = [], []
    u0, u1 = u_range
    for v in rows:
        p = gray[v, u0:u1].astype(np.float64)
        base = np.median(p)
        i = int(np.argmax(p))
        if p[i] - base < min_contrast:
            continue
        half = base + 0.5 * (p[i] - base)
        a = i
        while a > 0 and p[a - 1] > half:
            a -= 1
        b = i
        while b < len(p) - 1 and p[b + 1] > half:
            b += 1
        wts = p[a:b + 1] - half
        vs.append(v)
        us.append(u0 + float(np.sum(np.arange(a, b + 1) * wts) / np.sum(wts)))
    return np.asarray(vs, float), np.asarray(us, float)


def line_fit_rms(v: np.ndarray, u: np.ndarray, reject_px: float = 5.0) -> tuple[float, float, float, float]:
    """Least-squares u = a v + b, refitted once without the samples more than ``reject_px`` off the
    first fit (stray bright blobs near the stripe). Returns (a, b, RMS residual px, inlier fraction)."""
    A = np.c_[v, np.ones_like(v)]
    coef, *_ = np.linalg.lstsq(A, u, rcond=None)
    keep = np.abs(u - A @ coef) <= reject_px
    coef, *_ = np.linalg.lstsq(A[keep], u[keep], rcond=None)
    r = u[keep] - A[keep] @ coef
    return float(coef[0]), float(coef[1]), float(np.sqrt(np.mean(r * r))), float(keep.mean())


def realdata_set(root, name: str):
    """``root / name``, or skip the test (with the reason) when that real data set is absent."""
    import pytest

    d = root / name
    if not d.is_dir():
        pytest.skip(f"real data set '{name}' not present")
    return d

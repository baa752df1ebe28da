"""Orientation-robust variant of Algorithm 1 (beyond the paper, which fails on lines perpendicular to
the heading, Fig. 12a: horizontal scan lines run *along* such lines).

1. split the class mask into connected components; each elongated component votes for its axis
   angle (second moments), weighted by its area;
2. group components whose angles agree within ``orientation_cluster_deg`` (dashes of one line, parallel
   lines); round blobs join the nearest group; split each group into collinear clusters (centroid offsets
   across the group's direction more than ``collinear_gap_px`` apart), one per line;
3. per group, rotate the mask about its centre so the group's direction is vertical (skipped when it is
   already within ``rotate_above_deg`` of vertical, which is then exactly Algorithm 1 on that group);
   (fast path: when no scan-line run is longer than ``steep_run_px``, no group needs rotating and
   Algorithm 1 runs on the whole mask; if its lines leave a quarter of the scan-line runs unexplained,
   e.g. dashed lines crossing the scan lines obliquely while the ego turns, the groups are fitted instead);
4. run Algorithm 1 (:func:`~linemark.fitting.scanline.fit_scanlines`); remove the pixels the fitted
   lines explain and run it again on the rest (up to ``max_passes``), so lines whose scan lines have a
   different intersection count than the majority are found too;
5. rotate the fitted lines back.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine
from linemark.fitting.scanline import ScanRuns, fit_scanlines, scan_runs
from linemark.landmarks import LandmarkType

_ELONGATION = 3.0   # eigenvalue ratio above which a component has a meaningful axis


def component_axes(mask: np.ndarray, min_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Connected components of ``mask`` (H, W) bool -> (labels (H, W) int32, ids (K,), axis angle (K,)
    in [0, pi) of the direction in (u, v) measured from +u, elongation (K,), area (K,))."""
    return _components(mask, min_px)[:5]


def _components(mask: np.ndarray, min_px: int):
    """:func:`component_axes` plus the centroids (K, 2) (u, v) px and the set pixels: (their columns (N,) and
    rows (N,) int, their labels (N,), the number of labels including the background's 0).

    The labels come from ``cv2.connectedComponents`` and the moments from ``np.bincount`` over the set
    pixels (centred on each component's centroid): OpenCV's ``connectedComponentsWithStats`` takes about
    five times as long on a BEV mask, whatever it holds, and one ``cv2.moments`` per component is a Python
    loop. The same central moments (to rounding) as ``cv2.moments`` of each component."""
    n, labels = cv2.connectedComponents(mask.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    idx = np.flatnonzero(mask)                               # (N,) the set pixels (a bool mask: fast)
    lab = labels.ravel()[idx]
    pv, pu = np.divmod(idx, mask.shape[1])
    u, v = pu.astype(np.float64), pv.astype(np.float64)
    m00 = np.bincount(lab, minlength=n).astype(np.float64)   # (n,) areas (label 0 has no set pixel)
    ids = np.flatnonzero(m00 >= max(min_px, 1))
    ids = ids[ids > 0]
    cu = np.bincount(lab, u, n) / np.maximum(m00, 1.0)
    cv = np.bincount(lab, v, n) / np.maximum(m00, 1.0)
    du, dv = u - cu[lab], v - cv[lab]
    cuu = np.bincount(lab, du * du, n)[ids]
    cvv = np.bincount(lab, dv * dv, n)[ids]
    cuv = np.bincount(lab, du * dv, n)[ids]
    angle = np.mod(0.5 * np.arctan2(2 * cuv, cuu - cvv), np.pi)
    tr, det = cuu + cvv, cuu * cvv - cuv * cuv
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    elong = (tr / 2 + disc) / np.maximum(tr / 2 - disc, 0.25 * m00[ids])
    return labels, ids, angle, elong, m00[ids], np.stack([cu[ids], cv[ids]], axis=1), (pu, pv, lab, n)


def split_collinear(members: np.ndarray, centroids: np.ndarray, axis_angle: float, gap_px: float) -> list[np.ndarray]:
    """Members of one angle group -> clusters of collinear components: centroids projected on the group's
    normal, split where consecutive offsets differ by more than ``gap_px`` (the dashes of one line stay
    together, parallel lines part)."""
    if len(members) < 2:
        return [members]
    normal = np.array([-np.sin(axis_angle), np.cos(axis_angle)])
    off = centroids[members] @ normal
    order = np.argsort(off)
    cuts = np.nonzero(np.diff(off[order]) > gap_px)[0] + 1
    return [members[c] for c in np.split(order, cuts)]


def group_by_angle(angle: np.ndarray, elong: np.ndarray, area: np.ndarray, tol_rad: float) -> list[tuple[np.ndarray, float]]:
    """Greedy clustering of axis angles (mod pi) -> list of (member indices, group angle in [0, pi))."""
    order = np.argsort(-area)
    centres: list[complex] = []   # doubled-angle unit vectors weighted by area
    members: list[list[int]] = []
    blobs: list[int] = []
    for i in order:
        if elong[i] < _ELONGATION:
            blobs.append(int(i))
            continue
        z = np.exp(2j * angle[i])
        best, best_d = -1, tol_rad
        for g, c in enumerate(centres):
            d = abs(np.angle(z / (c / abs(c)))) / 2
            if d <= best_d:
                best, best_d = g, d
        if best < 0:
            centres.append(area[i] * z)
            members.append([int(i)])
        else:
            centres[best] += area[i] * z
            members[best].append(int(i))
    if not members:
        return [(np.array(blobs, np.int64), np.pi / 2)] if blobs else []
    for i in blobs:   # round blobs (noise, crossings) join the group nearest in angle
        z = np.exp(2j * angle[i])
        g = int(np.argmin([abs(np.angle(z / (c / abs(c)))) for c in centres]))
        members[g].append(i)
    return [(np.array(m, np.int64), float(np.mod(np.angle(c) / 2, np.pi))) for m, c in zip(members, centres, strict=True)]


def rotation_to_vertical(axis_angle: float, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Rotation (2, 2) and offset (2,) with ``p' = R p + o`` taking direction ``axis_angle`` to vertical,
    into a square canvas (side, side) large enough to hold the whole rotated image."""
    delta = np.pi / 2 - axis_angle
    c, s = np.cos(delta), np.sin(delta)
    R = np.array([[c, -s], [s, c]])
    h, w = shape
    side = math.ceil(np.hypot(h, w)) + 2
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    o = np.array([(side - 1) / 2, (side - 1) / 2]) - R @ centre
    return R, o, (side, side)


def _peel(mask: np.ndarray | None, landmark: LandmarkType, cfg: FittingConfig,
          runs: ScanRuns | None = None) -> list[FittedLine]:
    """Algorithm 1, repeated on the scan-line runs not explained by the lines found so far."""
    if runs is None:
        runs = scan_runs(mask, cfg.scan_interval_px, cfg.min_run_px)
    return _peel_rest(mask, landmark, cfg, runs)[0]


def _peel_rest(mask: np.ndarray | None, landmark: LandmarkType, cfg: FittingConfig,
               runs: ScanRuns | None = None) -> tuple[list[FittedLine], int]:
    """:func:`_peel` -> (lines, number of scan-line runs no line explains)."""
    if runs is None:
        runs = scan_runs(mask, cfg.scan_interval_px, cfg.min_run_px)
    out: list[FittedLine] = []
    for _ in range(cfg.max_passes):
        if len(runs.run_scan) < cfg.min_scan_rows:
            break
        fit = fit_scanlines(mask, landmark, cfg, runs=runs)
        if not fit.lines:
            break
        out.extend(fit.lines)
        explained = fit.explained       # runs near a fitted line (within extent_tolerance_px)
        if not explained.any():
            break
        keep = ~explained
        runs = ScanRuns(runs.rows, runs.run_scan[keep], runs.start_u[keep], runs.end_u[keep])
    return out, len(runs.run_scan)


def all_steep(runs: ScanRuns, cfg: FittingConfig) -> bool:
    """True when no scan-line run is longer than ``steep_run_px`` (every line crosses the rows steeply)."""
    return not (runs.end_u - runs.start_u + 1 > cfg.steep_run_px).any()


def fit_oriented(mask: np.ndarray | None, landmark: LandmarkType, cfg: FittingConfig,
                 runs: ScanRuns | None = None, make_mask: Callable[[], np.ndarray] | None = None) -> list[FittedLine]:
    """Orientation-robust Algorithm 1 on one class mask (H, W) bool -> fitted lines (BEV px).

    Fast path: when no scan-line run is longer than ``steep_run_px`` every line crosses the scan lines
    steeply, so no rotation is needed and the component analysis is skipped. ``runs``: the scan-line
    runs of ``mask`` when the caller has them; ``mask`` may then be None, with ``make_mask`` building it
    on demand (only the component analysis needs the whole mask)."""
    if runs is None:
        runs = scan_runs(mask, cfg.scan_interval_px, cfg.min_run_px)
    if all_steep(runs, cfg):
        lines, rest = _peel_rest(mask, landmark, cfg, runs)
        # Algorithm 1 assumes every scan line crosses every line; dashed lines at an angle (the ego turning)
        # break that, and the scan lines then explain little: fit collinear groups of pieces instead
        if rest < max(cfg.min_scan_rows, 0.25 * len(runs.run_scan)) or (mask is None and make_mask is None):
            return lines
    if mask is None and make_mask is not None:
        mask = make_mask()
    if mask is None:
        raise ValueError("fit_oriented: the mask is needed when some lines are not steep")
    _, ids, angle, elong, area, cents, (pu, pv, lab, n_labels) = _components(mask, cfg.min_component_px)
    if len(ids) == 0:
        return []
    out: list[FittedLine] = []
    groups = [(m, a) for members, a in group_by_angle(angle, elong, area, np.deg2rad(cfg.orientation_cluster_deg))
              for m in split_collinear(members, cents, a, cfg.collinear_gap_px)]
    for members, group_angle in groups:
        lut = np.zeros(n_labels, bool)
        lut[ids[members]] = True
        sel = lut[lab]
        gu, gv = pu[sel], pv[sel]                                  # the group's pixels
        delta = np.pi / 2 - group_angle
        delta = (delta + np.pi / 2) % np.pi - np.pi / 2
        if abs(delta) < np.deg2rad(cfg.rotate_above_deg):
            out.extend(_peel_crop(gu, gv, landmark, cfg))
            continue
        R, o, size = rotation_to_vertical(group_angle, mask.shape)
        # the group's pixels rotated into the canvas, with a margin (a canvas pixel takes its nearest source
        # pixel, within 0.71 px): only that window of the canvas is warped, from the group's bounding box
        ru, rv = R @ np.array([[gu.min(), gu.max(), gu.min(), gu.max()], [gv.min(), gv.min(), gv.max(), gv.max()]],
                              np.float64) + o[:, None]
        cx0, cy0 = max(int(math.floor(ru.min())) - 2, 0), max(int(math.floor(rv.min())) - 2, 0)
        cy0 -= cy0 % cfg.scan_interval_px                         # (the canvas's scan lines: see _peel_crop)
        cx1, cy1 = min(int(math.ceil(ru.max())) + 3, size[1]), min(int(math.ceil(rv.max())) + 3, size[0])
        src, sx0, sy0 = _box_mask(gu, gv, np.uint8)
        shift = np.array([cx0, cy0], np.float64)
        M = np.hstack([R, (R @ np.array([sx0, sy0], np.float64) + o - shift)[:, None]])
        rot = cv2.warpAffine(src, M, (cx1 - cx0, cy1 - cy0), flags=cv2.INTER_NEAREST) > 0
        for ln in _peel(rot, landmark, cfg):
            p = R.T @ (ln.point_px + shift - o)
            d = R.T @ ln.direction_px
            out.append(FittedLine(landmark, p, d, ln.t0, ln.t1, ln.n_points, ln.score))
    return out


def _peel_crop(u: np.ndarray, v: np.ndarray, landmark: LandmarkType, cfg: FittingConfig) -> list[FittedLine]:
    """:func:`_peel` of the mask of the pixels ``u, v`` (N,) int, on their bounding box only: the box starts on a
    multiple of ``scan_interval_px`` rows, so its scan lines are the whole mask's; the lines are moved back."""
    sub, x0, y0 = _box_mask(u, v, bool, cfg.scan_interval_px)
    off = np.array([x0, y0], np.float64)
    return [FittedLine(ln.type, ln.point_px + off, ln.direction_px, ln.t0, ln.t1, ln.n_points, ln.score)
            for ln in _peel(sub, landmark, cfg)]


def _box_mask(u: np.ndarray, v: np.ndarray, dtype, row_align: int = 1) -> tuple[np.ndarray, int, int]:
    """The mask (1 / True at the pixels ``u, v`` (N,) int) of their bounding box, its top row rounded down to a
    multiple of ``row_align`` -> (mask, x0, y0): mask pixel (r, c) is pixel (y0 + r, x0 + c)."""
    x0, y0 = int(u.min()), int(v.min())
    y0 -= y0 % row_align
    box = np.zeros((int(v.max()) - y0 + 1, int(u.max()) - x0 + 1), dtype)
    box[v - y0, u - x0] = 1
    return box, x0, y0

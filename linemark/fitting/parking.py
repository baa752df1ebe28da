"""Longitudinal parking lines (paper §3.2.3, after Algorithm 1).

The parking mask holds the longitudinal lines (along the slot entrances / slot ends) and the slot
dividers across them. Horizontal scan lines would cut the dividers too, so, as the paper does:

1. rotate the mask by the rotation angle of the lane/median lines (the aisle direction; the ego
   heading when none was found) so that the longitudinal lines run vertically;
2. traverse it longitudinally: keep only vertical runs of at least ``parking_min_run_m`` (a morphological
   opening with a vertical 1 x L kernel), which removes the dividers whatever their number;
3. group the kept pixels into lines by column (gaps > ``parking_group_gap_px`` split);
4. rotate each group's points back and fit the line by least squares.

The angle is refined once from the fitted lines themselves when it was off by more than 1 degree.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine, doubled_angle_sum
from linemark.fitting.oriented import rotation_to_vertical
from linemark.landmarks import LandmarkType

_HALF_DEGREE = math.radians(0.5)     # (= np.deg2rad: the same product)


def _axis_angle_of_heading(heading_rad: float) -> float:
    """Ego heading of a line -> its direction angle in BEV (u, v) from +u, in [0, pi)."""
    # ego direction (cos h, sin h) -> BEV (du, dv) = (-sin h, -cos h)
    return math.atan2(-math.cos(heading_rad), -math.sin(heading_rad)) % math.pi


def longitudinal_runs(mask: np.ndarray, axis_angle: float, min_run_px: int, row_step: int = 1
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotate ``mask`` (H, W) bool so ``axis_angle`` is vertical and keep vertical runs >= ``min_run_px``.
    Returns (kept rotated mask, R, o) with rotated points ``p' = R p + o``; the kept mask holds every
    ``row_step``-th row of the rotated mask (row k of it is rotated row ``k * row_step``). Only the
    bounding box of the mask is rotated (speed); within 0.5 degrees of vertical it is not rotated at all:
    a line of width w tilted by d has vertical runs of w / sin(d), still longer than ``min_run_px``."""
    kept, (k0, c0), R, o, (n_rows, n_cols) = _longitudinal_runs(mask, _bbox(mask), axis_angle, min_run_px, row_step)
    full = np.zeros((n_rows, n_cols), bool)
    full[k0:k0 + kept.shape[0], c0:c0 + kept.shape[1]] = kept > 0
    return full, R, o


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(v0, v1, u0, u1): rows v0..v1-1 and columns u0..u1-1 hold every pixel of ``mask`` (v0 == v1: no pixel)."""
    u0, v0, w, h = cv2.boundingRect(mask.view(np.uint8))
    return v0, v0 + h, u0, u0 + w


def _longitudinal_runs(mask: np.ndarray, bbox: tuple[int, int, int, int], axis_angle: float, min_run_px: int,
                       row_step: int) -> tuple[np.ndarray, tuple[int, int], np.ndarray, np.ndarray, tuple[int, int]]:
    """:func:`longitudinal_runs` without the work on canvas rows and columns that are empty anyway: returns
    (kept (K, S) uint8 0/1 = rows ``k0 ..`` and columns ``c0 ..`` of the kept mask, (k0, c0), R, o, the
    (rows, columns) of the whole kept mask).

    Exactly the same pixels: the nearest-neighbour warp computes every output pixel on its own, so leaving
    out the canvas rows below and the columns right of the rotated crop changes nothing; the vertical
    1 x L opening only mixes pixels of one column within L rows, so it is run on the columns of the rotated
    crop and its rows plus L empty rows above and below (where the canvas border is nearer, it is the
    border as before)."""
    v0, v1, u0, u1 = bbox
    crop = mask[v0:v1, u0:u1].view(np.uint8)
    length = max(math.ceil(min_run_px / row_step), 1)
    kernel = np.ones((length, 1), np.uint8)
    if abs((np.pi / 2 - axis_angle + np.pi / 2) % np.pi - np.pi / 2) < _HALF_DEGREE:
        R, o = np.eye(2), -np.array([u0, v0], np.float64)
        sub = crop[::row_step]
        return cv2.morphologyEx(sub, cv2.MORPH_OPEN, kernel), (0, 0), R, o, sub.shape
    R, oc, (side, _) = rotation_to_vertical(axis_angle, crop.shape)
    o = oc - R @ np.array([u0, v0], np.float64)
    n_rows = -(-side // row_step)
    # canvas rows / columns that can hold a crop pixel: the rotated crop's corners +- 1 (nearest neighbour: 0.5)
    h, w = crop.shape
    (r00, r01), (r10, r11) = R.tolist()
    corners = [(x, y) for x in (0, w - 1) for y in (0, h - 1)]
    xs = [r00 * x + r01 * y + float(oc[0]) for x, y in corners]
    ys = [r10 * x + r11 * y + float(oc[1]) for x, y in corners]
    c0 = max(math.floor(min(xs) - 1), 0)
    c1 = min(math.ceil(max(xs) + 1) + 1, side)
    k0 = max(math.floor(min(ys) - 1) // row_step - length, 0)
    k1 = min(math.ceil(max(ys) + 1) // row_step + 1 + length, n_rows)
    rot = _warp_rows(crop, np.concatenate([R, oc[:, None]], axis=1), c1, min(k1 * row_step, side), row_step)
    kept = cv2.morphologyEx(rot[k0:, c0:], cv2.MORPH_OPEN, kernel)
    return kept, (k0, c0), R, o, (n_rows, side)


def _warp_rows(src: np.ndarray, M: np.ndarray, width: int, height: int, row_step: int) -> np.ndarray:
    """Every ``row_step``-th row of ``cv2.warpAffine(src, M, (width, height), flags=cv2.INTER_NEAREST)``
    ((ceil(height / row_step), width), same dtype), without warping the rows in between.

    The warp maps each output pixel (x, y) through the inverse of ``M`` on its own; output row k of the
    inverse map with its y column scaled by ``row_step`` is output row ``k * row_step`` of the plain one.
    For a power-of-two step the scaling is exact in floating point, so every pixel is the same (tested);
    any other step warps all rows and slices them."""
    if row_step & (row_step - 1):
        return cv2.warpAffine(src, M, (width, height), flags=cv2.INTER_NEAREST)[::row_step]
    inv = cv2.invertAffineTransform(M)
    inv[:, 1] *= row_step
    return cv2.warpAffine(src, inv, (width, -(-height // row_step)), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)


def _border_rows(sub: np.ndarray, k_first: int, g0: int, R: np.ndarray, o: tuple[float, float], row_step: int,
                 width_px: int, margin_px: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Rows of a group whose pixels reach a side border of the BEV (u = -0.5 or W - 0.5): (K,) bool for
    the border at larger group columns, (K,) bool for the one at smaller columns, and each row's first
    and last set column; None when no row of the group can reach a border (the usual case).

    ``sub`` (K, S) holds the group's kept pixels, rows ``k_first ..`` of the kept mask (rotated
    v' = k * row_step), columns ``g0 ..`` (u' - c0, with ``o`` already shifted by c0). A line that leaves
    the BEV sideways has only part of its paint width on such rows, so their centre lies inside the true
    one: up to half the paint width (3 px of a 0.18 m line at 0.03 m/px) for a line along the border."""
    (r00, r01), (r10, r11) = R.tolist()
    if abs(r00) < 0.5:                  # the side borders run along these rows, not across them
        return None
    # u = r00 (u' - o0) + r10 (v' - o1): the group-column of the border u = b on each row, linear in the
    # row, so its extremes over the rows are at the first and the last row: the usual case (the group's
    # columns clear of both borders on every row) is decided there, in Python floats
    ends_lo, ends_hi = [], []
    for kk in (k_first, k_first + len(sub) - 1):
        ve = kk * row_step - o[1]
        r_e = (width_px - 0.5 - r10 * ve) / r00 + o[0] - g0
        l_e = (-0.5 - r10 * ve) / r00 + o[0] - g0
        ends_lo.append(min(l_e, r_e))
        ends_hi.append(max(l_e, r_e))
    if sub.shape[1] - 0.5 < min(ends_hi) - margin_px and -0.5 > max(ends_lo) + margin_px:
        return None
    v = np.arange(k_first, k_first + len(sub), dtype=np.float64) * row_step - o[1]
    right = (width_px - 0.5 - r10 * v) / r00 + o[0] - g0
    left = (-0.5 - r10 * v) / r00 + o[0] - g0
    lo, hi = np.minimum(left, right), np.maximum(left, right)
    has = sub.max(axis=1) > 0
    first = np.argmax(sub > 0, axis=1)
    last = sub.shape[1] - 1 - np.argmax(sub[:, ::-1] > 0, axis=1)
    cut_hi, cut_lo = has & (last + 0.5 >= hi - margin_px), has & (first - 0.5 <= lo + margin_px)
    return (cut_hi, cut_lo, first, last) if cut_hi.any() or cut_lo.any() else None


def _uncut_rows(count: np.ndarray, col_sum: np.ndarray, border, w_ref: float | None, min_rows: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """The per-row least-squares weights (pixel count, sum of columns) of a group, corrected for the rows
    a side border of the BEV cuts: left out when at least half the rows (and ``min_rows``) are whole;
    else, with the paint width ``w_ref`` of the whole rows of the frame's other lines, each cut row's
    centre is put ``w_ref / 2`` from its inner edge (its weight that of a whole row); else unchanged."""
    cut_hi, cut_lo, first, last = border
    cut = cut_hi | cut_lo
    rows = count > 0
    if np.count_nonzero(rows & ~cut) >= max(min_rows, np.count_nonzero(rows) // 2):
        return np.where(cut, 0.0, count), np.where(cut, 0.0, col_sum)
    if w_ref is None:
        return count, col_sum
    fix = cut & (count < w_ref) & ~(cut_hi & cut_lo)
    centre = np.where(cut_hi, first - 0.5 + w_ref / 2, last + 0.5 - w_ref / 2)
    return np.where(fix, w_ref, count), np.where(fix, w_ref * centre, col_sum)


def _fit_groups(kept: np.ndarray, R: np.ndarray, o: np.ndarray, cfg: FittingConfig, row_step: int,
                k0: int = 0, c0: int = 0, width_px: int | None = None) -> list[FittedLine]:
    """Group the kept pixels (``kept`` (K, S) bool or 0/1 uint8: rows ``k0 ..`` and columns ``c0 ..`` of the
    kept mask, rotated row ``v' = k * row_step``, column ``u'``) by column and fit each group by least squares
    ``u' = a v' + c``; the lines are
    rotated back with ``p = R^T (p' - o)``. Per group, the sums of the least squares are the image moments
    of the group's columns (exact integer sums), and the visible extent (min / max of the
    position t along the line over the pixels) is looked for only in the first and last rows of the
    group that can hold it: one row further down lowers t by ``row_step / |d|`` while the columns can
    change it by at most ``|a| * width / |d|``.

    ``width_px`` (the BEV width): rows where a group reaches the left or right BEV border
    (:func:`_border_rows`) hold only part of the paint width; :func:`_uncut_rows` corrects their weight
    in the least squares (they still count for the visible extent)."""
    kept = kept.view(np.uint8)
    cols = kept.max(axis=0).nonzero()[0]         # (max, not any: no cast of the image to bool)
    if len(cols) == 0:
        return []
    o = (float(o[0]) - c0, float(o[1]))          # columns of ``kept`` are u' - c0
    # groups: runs of columns with gaps of at most parking_group_gap_px (Python ints: a few dozen columns)
    cols = cols.tolist()
    starts, ends = [cols[0]], []
    for prev, col in zip(cols[:-1], cols[1:], strict=True):
        if col - prev > cfg.parking_group_gap_px:
            ends.append(prev)
            starts.append(col)
    ends.append(cols[-1])
    (r00, r01), (r10, r11) = R.tolist()
    o0, o1 = float(o[0]), float(o[1])
    lines = []
    groups = []
    for g0, g1 in zip(starts, ends, strict=True):
        # the group's rows k_min .. k_max (``sub``: its pixels there) and its image moments
        # m_pq = sum of column^p row^q over its pixels, column from g0, row = row of ``kept``
        _, k_min, _, n_rows = cv2.boundingRect(kept[:, g0: g1 + 1])
        k_max = k_min + n_rows - 1
        sub = kept[k_min: k_max + 1, g0: g1 + 1]
        mo = cv2.moments(sub)                    # (0/1 pixels: the plain moments; faster than binaryImage)
        n = int(mo["m00"])
        if n < 2 or (k_max - k_min) * row_step < 1:
            continue
        # (cv2's rows count from k_min; exact integers in doubles, so shifting them is exact)
        m = (mo["m00"], mo["m10"], mo["m01"] + k_min * mo["m00"], mo["m11"] + k_min * mo["m10"],
             mo["m02"] + 2 * k_min * mo["m01"] + k_min * k_min * mo["m00"])
        border = None if width_px is None else _border_rows(sub, k0 + k_min, g0, R, o, row_step, width_px)
        groups.append((g0, g1, sub, k_min, k_max, m, n, border))
    # the rows a side border cuts (rare) are reweighted (:func:`_uncut_rows`), with the paint width (pixels
    # per row) of the lines where they are whole: the per-row sums, only where needed
    w_ref = None
    if any(b is not None for *_, b in groups):
        counts = [_row_sums(sub)[0] for _, _, sub, *_ in groups]
        widths = [c if b is None else c[~(b[0] | b[1])] for c, (*_, b) in zip(counts, groups, strict=True)]
        widths = np.concatenate(widths) if widths else np.zeros(0)
        widths = widths[widths > 0]
        w_ref = float(np.median(widths)) if len(widths) >= cfg.min_scan_rows else None
    for g0, g1, sub, k_min, k_max, m, n, border in groups:
        if border is None:
            nw, m10, m01, m11, m02 = m
        else:
            count, col_sum = _uncut_rows(*_row_sums(sub), border, w_ref, cfg.min_scan_rows)
            k = np.arange(k_min, k_max + 1, dtype=np.float64)
            nw = float(count.sum())             # = n unless border rows were reweighted
            m10, m01 = float(col_sum.sum()), float(k @ count)
            m11, m02 = float(k @ col_sum), float((k * k) @ count)
        if nw <= 0 or m02 - m01 * m01 / nw <= 0:
            continue
        # least squares u' = a v' + c over the pixels u' = g0 + column, v' = (k0 + row) * row_step:
        # a = mu11 / (row_step mu02) with the central moments mu11 = m11 - m10 m01 / n, mu02 = m02 - m01^2 / n
        cy = m01 / nw
        a = (m11 - m10 * cy) / (row_step * (m02 - m01 * cy))
        c = (g0 + m10 / nw) - a * (row_step * (k0 + cy))
        # rotated frame: direction (a, 1) -> pointing to smaller v' is (-a, -1)
        hh = math.hypot(a, 1.0)
        d0, d1 = -a / hh, -1.0 / hh
        v_mid = ((k0 + k_min) * row_step + (k0 + k_max) * row_step) / 2.0
        p_u, p_v = a * v_mid + c, v_mid
        reach = int(abs(a) * (g1 - g0) / row_step) + 1
        k_top, k_bottom = min(k_min + reach, k_max), max(k_max - reach, k_min)
        t_hi = max(_t_ends(sub[: k_top - k_min + 1], k0 + k_min, g0, row_step, p_u, p_v, d0, d1))
        t_lo = min(_t_ends(sub[k_bottom - k_min:], k0 + k_bottom, g0, row_step, p_u, p_v, d0, d1))
        pu, pv = p_u - o0, p_v - o1
        lines.append(FittedLine(LandmarkType.PARKING, np.array([r00 * pu + r10 * pv, r01 * pu + r11 * pv]),
                                np.array([r00 * d0 + r10 * d1, r01 * d0 + r11 * d1]), float(t_lo), float(t_hi), n))
    return lines


def _row_sums(sub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``sub`` (K, S) 0/1 uint8: the pixel count and the sum of the columns (K,) float64, exact."""
    count = cv2.reduce(sub, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S)[:, 0].astype(np.float64)
    # (float32 is exact for these integer sums; errstate: BLAS can leave a stale "invalid" flag when other
    # threads run onnxruntime, which numpy would report as a warning about this exact product)
    with np.errstate(invalid="ignore"):
        col_sum = (sub @ np.arange(sub.shape[1], dtype=np.float32)).astype(np.float64)
    return count, col_sum


def _t_ends(rows: np.ndarray, k_first: int, g0: int, row_step: int, p_u: float, p_v: float, d0: float,
            d1: float) -> list[float]:
    """Position t along the line of the first and the last set pixel of each row of ``rows`` (rows
    ``k_first ..`` of the kept mask): t is linear in the column, so a row's extremes are at those two."""
    out = []
    for r, row in enumerate(rows.tolist()):       # (0/1 values: the set columns are the 1s)
        if 1 not in row:
            continue
        dv = ((k_first + r) * row_step - p_v) * d1
        out.append(((row.index(1) + g0) - p_u) * d0 + dv)
        out.append(((len(row) - 1 - row[::-1].index(1) + g0) - p_u) * d0 + dv)
    return out


def fit_parking(mask: np.ndarray, cfg: FittingConfig, m_per_px: float,
                heading_rad: float = 0.0) -> list[FittedLine]:
    """Longitudinal parking lines of the parking mask (H, W) bool; ``heading_rad`` is the ego-frame
    angle of the aisle (from the lane/median fit, else 0 = the ego heading)."""
    bbox = _bbox(mask)
    if bbox[0] == bbox[1]:              # no pixel
        return []
    min_run = int(round(cfg.parking_min_run_m / m_per_px))
    angle = _axis_angle_of_heading(heading_rad)
    lines: list[FittedLine] = []
    step = max(cfg.scan_interval_px // 2, 1)
    for _ in range(2):
        kept, (k0, c0), R, o, _ = _longitudinal_runs(mask, bbox, angle, min_run, step)
        lines = _fit_groups(kept, R, o, cfg, step, k0, c0, width_px=mask.shape[1])
        if not lines:
            return []
        z = doubled_angle_sum([float(ln.n_points) for ln in lines],
                              [math.atan2(dv, du) for du, dv in (ln.direction_px.tolist() for ln in lines)])
        refined = (math.atan2(z.imag, z.real) / 2) % math.pi         # (= np.mod)
        diff = abs((refined - angle + np.pi / 2) % np.pi - np.pi / 2)
        if diff <= np.deg2rad(1.0) or diff > np.deg2rad(15.0):
            break
        angle = refined
    return lines

"""Algorithm 1 of the paper (§3.2.3): lane- and median-line fitting by horizontal scan lines.

Step 1  scan lines ``l_1..l_n`` at equal row intervals cross the class mask; each returns its
        intersection points ``c_i`` (the left and the right edge of every run of mask pixels);
Step 2  ``c*`` = the most frequent count among the scan lines that meet the mask at all
        (ties go to the larger count, i.e. to more lines);
Step 3  keep only the scan lines with exactly ``c*`` intersections;
Step 4  on each kept scan line take its intersection points in order ``p_i1 .. p_ic*``;
Step 5  line k (k = 1 .. c*/2) is the least-squares fit ``u = a v + c`` of the points
        ``{p_i(2k-1), p_i(2k)}`` of all kept scan lines.

The visible extent of each line is the span, along the line, of the run centres of *all* scan lines
(kept or not) that lie within ``extent_tolerance_px`` of it. Everything is in BEV pixels (u, v).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine
from linemark.landmarks import LandmarkType


@dataclass(frozen=True)
class ScanRuns:
    """Runs of mask pixels on the scan lines: ``rows`` (n,) scanned rows; per run (R,): ``run_scan``
    index into ``rows``, ``start_u`` / ``end_u`` first and last pixel column (the two intersections)."""

    rows: np.ndarray
    run_scan: np.ndarray
    start_u: np.ndarray
    end_u: np.ndarray

    @property
    def counts(self) -> np.ndarray:
        """(n,) intersection count per scan line (two per run)."""
        return 2 * np.bincount(self.run_scan, minlength=len(self.rows))

    def centres_uv(self) -> np.ndarray:
        """(R, 2) run centres (u, v)."""
        return np.stack([(self.start_u + self.end_u) / 2.0, self.rows[self.run_scan].astype(np.float64)], axis=1)


@dataclass(frozen=True)
class ScanFit:
    """Result of :func:`fit_scanlines` with the intermediate values of every step (for tests and plots)."""

    lines: list[FittedLine]
    runs: ScanRuns
    c_star: int
    kept_rows: np.ndarray
    explained: np.ndarray | None = None   # (R,) bool: runs explained by a line (see oriented._peel); None: no line


def scan_runs(mask: np.ndarray, interval_px: int, min_run_px: int = 1, class_id: int | None = None) -> ScanRuns:
    """Step 1: the runs of ``mask`` (H, W) bool on rows ``interval/2, interval/2 + interval, ...``.
    With ``class_id``, ``mask`` is a class-id image and the runs are those of ``mask == class_id`` (only
    the scan lines are compared)."""
    h, w = mask.shape
    rows = np.arange(interval_px // 2, h, interval_px)
    sub = mask[rows] if class_id is None else mask[interval_px // 2::interval_px] == class_id   # (the rows)
    # the set pixels of the scan lines in row-major order; a run is a stretch of consecutive columns
    # (flat index over rows padded by one column, so a run never continues on the next scan line)
    # (flatnonzero + divmod: numpy's 2-D nonzero is ~10x slower on these sizes)
    if not sub.any():                   # (cheaper than counting the pixels of an absent class)
        e = np.zeros(0, np.float64)
        return ScanRuns(rows, np.zeros(0, np.intp), e, e)
    flat = sub.ravel().nonzero()[0]
    r, u = np.divmod(flat, w)
    key = flat + r                                      # = r * (w + 1) + u
    brk = (key[1:] - key[:-1] != 1).nonzero()[0]         # (array methods: numpy's wrappers cost more here)
    first = np.concatenate(([0], brk + 1))
    last = np.concatenate((brk, [len(flat) - 1]))
    rs, us, ue = r[first], u[first], u[last]
    if min_run_px > 1:
        keep = (ue - us + 1) >= min_run_px
        rs, us, ue = rs[keep], us[keep], ue[keep]
    return ScanRuns(rows, rs, us.astype(np.float64), ue.astype(np.float64))


def most_frequent_count(counts: np.ndarray) -> int:
    """Step 2: the most frequent non-zero intersection count (ties -> the larger); 0 if none."""
    freq = np.bincount(np.asarray(counts, np.int64)).tolist()     # (Python ints: a handful of counts)
    if len(freq) < 2:
        return 0
    freq[0] = 0                     # a scan line that meets nothing carries no information
    best = max(freq)
    if best == 0:
        return 0
    return len(freq) - 1 - freq[::-1].index(best)    # the largest count with the top frequency


def fit_scanlines(mask: np.ndarray | None, landmark: LandmarkType, cfg: FittingConfig,
                  runs: ScanRuns | None = None) -> ScanFit:
    """Algorithm 1 on one class mask (H, W) bool -> the ``c*/2`` fitted lines (BEV px). ``runs``: the
    mask's scan-line runs (:func:`scan_runs`) when the caller has them (``mask`` is then not read).

    Step 5 is solved for all ``c*/2`` lines at once (the same least squares as
    :func:`~linemark.fitting.lines.fit_u_of_v` per line: every line has the same rows), and so is the
    visible extent (:func:`~linemark.fitting.lines.extent_along` per line)."""
    if runs is None:
        runs = scan_runs(mask, cfg.scan_interval_px, cfg.min_run_px)
    counts = runs.counts
    c_star = most_frequent_count(counts)
    is_kept = counts == c_star
    kept = is_kept.nonzero()[0] if c_star else np.zeros(0, np.int64)
    if c_star == 0 or len(kept) < cfg.min_scan_rows:
        return ScanFit([], runs, c_star, runs.rows[kept])
    sel = is_kept[runs.run_scan]
    n_lines = c_star // 2
    starts = runs.start_u[sel].reshape(len(kept), n_lines)
    ends = runs.end_u[sel].reshape(len(kept), n_lines)
    kept_rows = runs.rows[kept]
    v_rows = kept_rows.astype(np.float64)
    # step 5, per line k: least squares u = a v + c through {(start_ik, v_i), (end_ik, v_i)} over kept rows i
    v_mean = float(v_rows.sum()) / len(v_rows)          # = v_rows.mean()
    both = starts + ends
    u_mean = both.sum(axis=0) / (2 * len(kept))          # (integer columns: every sum is exact, in any order)
    dv = v_rows - v_mean
    denom = 2.0 * float(dv @ dv)
    a = (dv @ (both - 2.0 * u_mean)) / denom if denom > 0 else np.zeros(n_lines)
    c = u_mean - a * v_mean
    # line k: point (a v_mean + c, v_mean), unit direction (-a, -1) / |.| (towards smaller v)
    pu = a * v_mean + c
    norm = np.hypot(a, 1.0)
    du, dvv = -a / norm, -1.0 / norm
    # visible extent: the run centres of all scan lines within extent_tolerance_px of the line; (L, R) arrays,
    # one row per line (numpy is slow on reductions over the short axis of (R, L) ones)
    cu = (runs.start_u + runs.end_u) / 2.0
    rv = runs.rows[runs.run_scan].astype(np.float64) - v_mean
    ru = cu - pu[:, None]
    du_, dv_ = du[:, None], dvv[:, None]
    t = ru * du_ + rv * dv_
    near = np.abs(ru * dv_ - rv * du_) <= cfg.extent_tolerance_px
    any_near = near.any(axis=1)
    t0 = np.where(near, t, np.inf).min(axis=1)
    t1 = np.where(near, t, -np.inf).max(axis=1)
    lines: list[FittedLine] = []
    for k in range(n_lines):
        if not any_near[k]:
            continue
        lines.append(FittedLine(landmark, np.array([pu[k], v_mean]), np.array([du[k], dvv[k]]),
                                float(t0[k]), float(t1[k]), n_points=len(kept)))
    # the runs a fitted line explains: those with their centre within extent_tolerance_px of it (all of them
    # inside its extent, which is their span; a line without near runs explains nothing), and those it crosses
    # within its extent: a run where two lines' paint merges on a scan line (a double median line whose strokes
    # touch) holds both lines, and left unexplained its centre, between them, would give a third line
    u_at = pu[:, None] + a[:, None] * rv                          # (L, R) each line's column on each run's row
    inside = (t >= t0[:, None]) & (t <= t1[:, None])
    crossed = (u_at >= runs.start_u) & (u_at <= runs.end_u) & inside & any_near[:, None]
    return ScanFit(lines, runs, c_star, kept_rows, (near | crossed).any(axis=0))

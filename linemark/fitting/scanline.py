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
from linemark.fitting.lines import FittedLine, extent_along, fit_u_of_v, line_from_u_of_v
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


def scan_runs(mask: np.ndarray, interval_px: int, min_run_px: int = 1) -> ScanRuns:
    """Step 1: the runs of ``mask`` (H, W) bool on rows ``interval/2, interval/2 + interval, ...``."""
    h, w = mask.shape
    rows = np.arange(interval_px // 2, h, interval_px)
    sub = np.zeros((len(rows), w + 2), np.int8)
    sub[:, 1:-1] = mask[rows]
    # each run gives +1 at its first pixel and -1 after its last: in row-major order they alternate
    nz = np.flatnonzero(np.diff(sub, axis=1))
    starts, ends = nz[0::2], nz[1::2]
    rs, us, ue = starts // (w + 1), starts % (w + 1), ends % (w + 1) - 1
    keep = (ue - us + 1) >= min_run_px
    return ScanRuns(rows, rs[keep], us[keep].astype(np.float64), ue[keep].astype(np.float64))


def most_frequent_count(counts: np.ndarray) -> int:
    """Step 2: the most frequent non-zero intersection count (ties -> the larger); 0 if none."""
    nz = counts[counts > 0]
    if len(nz) == 0:
        return 0
    values, freq = np.unique(nz, return_counts=True)
    best = freq.max()
    return int(values[freq == best].max())


def fit_scanlines(mask: np.ndarray, landmark: LandmarkType, cfg: FittingConfig,
                  runs: ScanRuns | None = None) -> ScanFit:
    """Algorithm 1 on one class mask (H, W) bool -> the ``c*/2`` fitted lines (BEV px)."""
    if runs is None:
        runs = scan_runs(mask, cfg.scan_interval_px, cfg.min_run_px)
    counts = runs.counts
    c_star = most_frequent_count(counts)
    kept = np.nonzero(counts == c_star)[0] if c_star else np.zeros(0, np.int64)
    if c_star == 0 or len(kept) < cfg.min_scan_rows:
        return ScanFit([], runs, c_star, runs.rows[kept])
    sel = np.isin(runs.run_scan, kept)
    n_lines = c_star // 2
    starts = runs.start_u[sel].reshape(len(kept), n_lines)
    ends = runs.end_u[sel].reshape(len(kept), n_lines)
    v_rows = runs.rows[kept].astype(np.float64)
    centres = runs.centres_uv()
    lines: list[FittedLine] = []
    for k in range(n_lines):
        u_pts = np.concatenate([starts[:, k], ends[:, k]])
        v_pts = np.concatenate([v_rows, v_rows])
        a, c = fit_u_of_v(u_pts, v_pts)
        point, direction = line_from_u_of_v(a, c, float(v_rows.mean()))
        t0, t1, n = extent_along(point, direction, centres, cfg.extent_tolerance_px)
        if n == 0:
            continue
        lines.append(FittedLine(landmark, point, direction, t0, t1, n_points=len(kept)))
    return ScanFit(lines, runs, c_star, v_rows.astype(np.int64))

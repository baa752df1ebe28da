"""How far could an ideal causal average cut the raw lines' errors? The headroom of the filtering backend.

The backend (``linemark/backend``) can only average a line's raw fits over the frames it has seen. If
the raw errors of one landmark were independent from frame to frame, averaging n frames would cut them
by sqrt(n). They are not: the network's mask of a line changes little between two frames 0.1 s apart,
so its error persists. This module measures that from the raw fits matched to ground truth
(:class:`~linemark.eval.metrics.LineScorer`, signed errors):

* per ground-truth line, its matched raw fits in frame order form a *track* (a new track after a gap
  of more than ``max_gap`` frames: by default the backend's ``max_misses``, after which it drops a track);
* the **ideal causal mean** of a track at frame k is the mean of its raw errors over its last ``w``
  frames (up to k). It is what a filter with perfect odometry, perfect association and a window of
  ``w`` frames would publish, expressed as an error;
* its p95 reduction is ``100 * (1 - p95|ideal mean| / p95|raw|)``, against the raw p95 of the
  same rows, per window;
* ``lag1_autocorr`` is the lag-1 autocorrelation of the errors about their track's mean (0 for white
  noise), pooled over tracks; ``bias_share`` is the share of the mean square error that is the
  tracks' own mean (which no averaging removes).

It is a guide, not a strict bound: a filter weighs its inputs otherwise (a Kalman gain, gating) and
is scored on the pairs matched both ways. The rows are the matched ones only, so errors are bounded by
the match rule (0.15 m mean distance); for the boundary line that bound is what its dC1 p95 is made of,
so the figure is reported for the painted lines (and for all lines). ``docs/evaluation.md`` (session 20) gives the measured headroom.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from linemark.backend.config import BackendConfig
from linemark.eval.metrics import LineScorer
from linemark.landmarks import LandmarkType

WINDOWS = (5, 10, 20)     # frames averaged by the ideal causal mean
MAX_GAP = BackendConfig().max_misses
ALL_TYPES = tuple(int(t) for t in LandmarkType)
PAINTED = tuple(t for t in ALL_TYPES if t != int(LandmarkType.VEHICLE_BOUNDARY))


def line_tracks(scorer: LineScorer, types: tuple[int, ...], max_gap: int = MAX_GAP) -> list[np.ndarray]:
    """The signed raw errors of each ground-truth line of ``types`` -> list of (n, 2) arrays (dC0 px/px,
    dC1 px) in frame order; one row per (frame, line) (the one with the smallest |dC1| where several
    detections matched it); split where more than ``max_gap`` frames pass between two rows."""
    best: dict[tuple[int, int], dict[int, tuple[float, float]]] = defaultdict(dict)
    for (frame, t, gid, _, _), (d0, d1) in zip(scorer.errors, scorer.signed, strict=True):
        if int(t) not in types:
            continue
        rows = best[(int(t), int(gid))]
        old = rows.get(int(frame))
        if old is None or abs(d1) < abs(old[1]):
            rows[int(frame)] = (d0, d1)
    out = []
    for rows in best.values():
        frames = sorted(rows)
        start = 0
        for i in range(1, len(frames) + 1):
            if i == len(frames) or frames[i] - frames[i - 1] > max_gap:
                out.append(np.array([rows[f] for f in frames[start:i]], np.float64).reshape(-1, 2))
                start = i
    return out


def causal_mean(e: np.ndarray, w: int) -> np.ndarray:
    """(n, k) rows -> (n, k) mean of each row and the ``w - 1`` before it (fewer at the start)."""
    c = np.cumsum(np.vstack([np.zeros((1, e.shape[1])), e]), axis=0)
    hi = np.arange(1, len(e) + 1)
    lo = np.maximum(0, hi - w)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def headroom(scorer: LineScorer, types: tuple[int, ...], windows: tuple[int, ...] = WINDOWS,
             max_gap: int = MAX_GAP) -> dict:
    """The module's figures for the raw errors of ``types``: ``n`` rows, ``tracks``, ``lag1_autocorr`` and
    ``bias_share`` per error (dC0, dC1; None without enough rows), ``p95_reduction_pct`` per window
    (``"5"``, ...) per error."""
    tracks = line_tracks(scorer, types, max_gap)
    keys = ("dC0", "dC1")
    n = sum(len(t) for t in tracks)
    out: dict = {"n": n, "tracks": len(tracks), "max_gap": max_gap,
                 "lag1_autocorr": dict.fromkeys(keys), "bias_share": dict.fromkeys(keys),
                 "p95_reduction_pct": {str(w): dict.fromkeys(keys) for w in windows}}
    if n < 2:
        return out
    raw = np.vstack(tracks)
    resid = np.vstack([t - t.mean(axis=0) for t in tracks])
    lagged = [(t[1:] - t.mean(axis=0)) * (t[:-1] - t.mean(axis=0)) for t in tracks if len(t) > 1]
    num = np.vstack(lagged).sum(axis=0) if lagged else np.zeros(2)
    ss, ms = (resid ** 2).sum(axis=0), (raw ** 2).mean(axis=0)
    p95 = np.percentile(np.abs(raw), 95, axis=0)
    for j, k in enumerate(keys):
        if ss[j] > 0:
            out["lag1_autocorr"][k] = round(float(num[j] / ss[j]), 3)
        if ms[j] > 0:
            out["bias_share"][k] = round(float(1.0 - ss[j] / len(raw) / ms[j]), 3)
    for w in windows:
        ideal = np.percentile(np.abs(np.vstack([causal_mean(t, w) for t in tracks])), 95, axis=0)
        for j, k in enumerate(keys):
            if p95[j] > 0:
                out["p95_reduction_pct"][str(w)][k] = round(float(100.0 * (1.0 - ideal[j] / p95[j])), 2)
    return out

"""Detection-to-track association (beyond the paper, which assumes one instance per landmark type).

Cost = the inconsistency sigma (paper eq. 4) between a detection and a track's prediction, only
between a detection and a track of the same landmark type; pairs above the gate are forbidden.
The assignment minimises the summed cost (Hungarian algorithm, ``scipy.optimize.linear_sum_assignment``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

_FORBIDDEN = 1e12


@dataclass(frozen=True)
class Assignment:
    """``pairs`` (K, 2) int (track index, detection index); unmatched tracks and detections (sorted)."""

    pairs: np.ndarray
    unmatched_tracks: np.ndarray
    unmatched_detections: np.ndarray


def assign(cost: np.ndarray, gate: float) -> Assignment:
    """Optimal one-to-one assignment on ``cost`` (T, D) with entries > ``gate`` (or NaN) forbidden."""
    cost = np.asarray(cost, np.float64)
    if cost.ndim < 2:
        cost = np.atleast_2d(cost)
    n_t, n_d = cost.shape
    if n_t == 0 or n_d == 0:
        return Assignment(np.zeros((0, 2), np.int64), np.arange(n_t), np.arange(n_d))
    # allowed partners of each track (finite cost <= gate; NaN and inf compare False)
    allowed = [[j for j, v in enumerate(row) if -math.inf < v <= gate] for row in cost.tolist()]
    cols = [j for row in allowed for j in row]
    if all(len(row) <= 1 for row in allowed) and len(set(cols)) == len(cols):
        # every track and every detection has at most one allowed partner: the optimum is exactly those
        # pairs (the common case; the same result as the Hungarian algorithm below, rows ascending)
        pairs = np.array([(i, row[0]) for i, row in enumerate(allowed) if row], np.int64).reshape(-1, 2)
    else:
        c = np.where(np.isfinite(cost) & (cost <= gate), cost, _FORBIDDEN)
        rows, cols_ = linear_sum_assignment(c)
        ok = c[rows, cols_] < _FORBIDDEN
        pairs = np.stack([rows[ok], cols_[ok]], axis=1).astype(np.int64)
    mt, md = set(pairs[:, 0].tolist()), set(pairs[:, 1].tolist())
    return Assignment(pairs, np.array([i for i in range(n_t) if i not in mt], np.int64),
                      np.array([j for j in range(n_d) if j not in md], np.int64))

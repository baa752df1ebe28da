"""Which frames the ego is turning in: the evaluation's split of the filter's p95 by the ego's motion.

The filter averages a line's raw fits over frames, carried into each new ego frame by the odometry. On
straight driving a line's raw errors scatter about a small bias and averaging removes the scatter; in a
turn the visible lines sweep through the BEV (short, diagonal, then lateral), the raw fits of one line are
biased the same way for many frames, and the average of the earlier frames trails them
(``docs/evaluation.md``, session 24). A pooled p95 mixes the two, so the report gives both
(``errors_common.by_motion``).

A frame is **turning** when the ego's yaw rate (from the odometry, |dyaw / dt| between consecutive frames)
exceeded ``TURN_RATE_DEG_S`` at any frame within the last ``TURN_WINDOW_S`` seconds (causal: the frames just
after a turn still hold the turn's lines and the filter's memory of them). A frame without a finite pose
has no rate of its own; the first frame after such a gap compares with the last pose, over the time between
them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from linemark.geometry.transforms import T_to_se2

TURN_RATE_DEG_S = 5.0     # deg/s: 0.5 deg per frame at 10 frames/s (the synthetic sequences' rate)
TURN_WINDOW_S = 1.5       # s: a frame counts as turning this long after the yaw rate last exceeded it


def yaw_of(T_world_ego: np.ndarray | None) -> float:
    """The ego's yaw (rad) of a 4x4 pose (x forward, y left, z up), NaN for None or a non-finite pose."""
    if T_world_ego is None:
        return float("nan")
    T = np.asarray(T_world_ego, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return float("nan")
    return T_to_se2(T)[2]


def turning_frames(timestamps_s: Sequence[float], yaw_rad: Sequence[float], rate_deg_s: float = TURN_RATE_DEG_S,
                   window_s: float = TURN_WINDOW_S) -> np.ndarray:
    """(N,) bool: which of N frames (in time order; ``timestamps_s`` (N,) s, ``yaw_rad`` (N,) rad, NaN where
    the pose is missing) are turning (see the module doc). Raises ValueError for mismatched lengths, a
    negative threshold or window, or timestamps that are not finite and strictly increasing."""
    t = np.asarray(timestamps_s, np.float64).reshape(-1)
    yaw = np.asarray(yaw_rad, np.float64).reshape(-1)
    if t.shape != yaw.shape:
        raise ValueError(f"turning_frames: {len(t)} timestamps but {len(yaw)} yaw angles")
    if rate_deg_s < 0 or window_s < 0:
        raise ValueError(f"turning_frames: rate {rate_deg_s} deg/s and window {window_s} s must be >= 0")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("turning_frames: timestamps must be finite and strictly increasing")
    n = len(t)
    out = np.zeros(n, bool)
    if n < 2:
        return out
    # the rate between consecutive finite poses over their own time step, unwrapped (a turn through +-180 deg
    # is one turn); a frame without a pose has none
    idx = np.flatnonzero(np.isfinite(yaw))
    rate = np.zeros(n)
    if len(idx) >= 2:
        rate[idx[1:]] = np.degrees(np.abs(np.diff(np.unwrap(yaw[idx])))) / np.diff(t[idx])
    fast = rate > rate_deg_s
    last_fast = -np.inf
    for i in range(n):
        if fast[i]:
            last_fast = t[i]
        out[i] = t[i] - last_fast <= window_s + 1e-9
    return out

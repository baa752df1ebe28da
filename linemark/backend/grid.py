"""The lot's grid as a prior on the tracked lines' slopes (beyond the paper).

A parking lot's painted lines run on one grid: the aisle's lane and median lines, the slot entrance and end
lines along it, the cross aisles across it. A short or partly hidden piece of paint is fitted a degree or more
off that grid, and the same bias repeats frame after frame (the same paint, the same occluder), so the line's own
Kalman filter cannot average it away. The other lines of the frame know the grid better. Per frame, when the
tracks are published (:meth:`~linemark.backend.tracker.LineTracker.published`):

1. every painted, confirmed track updated this frame is a *support* with its line angle phi in the BEV and
   the precision ``1 / var(phi)`` of its filtered slope; the grid angle is their precision-weighted mean of
   ``4 phi`` (lines along and across the grid agree mod 90 deg), taken twice: the second time only over the
   supports within ``2 * grid_tolerance_deg`` of the first (a slot divider of an angled row is off the grid);
2. each painted track within ``grid_tolerance_deg`` of the grid of the *other* supports (its own estimate left
   out) takes a pseudo-measurement of its slope at that grid, with the variance ``grid_std_deg ** 2`` (how far
   real paint deviates from the grid) plus the grid estimate's own ``1 / sum(precision)`` divided by the
   supports' agreement (their mean resultant length, squared); no grid is used when that agreement is below
   ``grid_min_agreement``;
3. the update turns the line about its centre (the intercept at the centre is kept, only the slope is
   measured): a Kalman update of the slope alone in the state re-expressed with the intercept at the centre's
   foot t (theta_c = theta + t beta), mapped back: the gain k = P_bb / (P_bb + r) on the slope's innovation and
   -t k on the intercept's. Only the published line takes it, so the state alone is returned, not its
   covariance.

Plain floats throughout: a frame has a dozen tracks, where numpy's per-call cost would be most of the time.

Angles: phi is the line's direction in the BEV measured from the v axis toward u, rad; a track on axis 'v' has
``phi = atan(beta)``, one on axis 'u' ``phi = pi / 2 - atan(beta)`` (the same mod 90 deg as ``-atan(beta)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def grid_weights(phi: Sequence[float], weight: Sequence[float], tolerance_rad: float) -> list[float]:
    """The supports' weights (N,) for the grid's second round (module docstring, step 1): ``weight`` where the
    line at ``phi`` (N,) rad lies within ``2 * tolerance_rad`` of the first round's grid (the weighted mean of
    ``4 phi``), else 0; all 0 without any weight."""
    w = [float(v) for v in weight]
    if not sum(w) > 0:
        return [0.0] * len(w)
    zc, zs = _resultant(phi, w)
    g = math.atan2(zs, zc) / 4
    return [wi if abs(_wrap_quarter(p - g)) <= 2 * tolerance_rad else 0.0 for p, wi in zip(phi, w, strict=True)]


def _resultant(phi: Sequence[float], w: Sequence[float]) -> tuple[float, float]:
    """The weighted sum of ``exp(4 i phi)``: (real, imaginary)."""
    return (sum(wi * math.cos(4 * p) for p, wi in zip(phi, w, strict=True) if wi),
            sum(wi * math.sin(4 * p) for p, wi in zip(phi, w, strict=True) if wi))


def _wrap_quarter(a: float) -> float:
    """An angle (rad) mod 90 deg into [-pi/4, pi/4)."""
    return (a + math.pi / 4) % (math.pi / 2) - math.pi / 4


def pull_to_grid(X: Sequence[Sequence[float]], var_beta: Sequence[float], axis_u: Sequence[bool],
                 support: Sequence[bool], target: Sequence[bool], tolerance_deg: float, std_deg: float,
                 min_agreement: float) -> tuple[list[tuple[float, float, float, float]], list[bool]]:
    """Line states ``X`` (N, 4) ``[c_p, c_q, theta, beta]`` (BEV px, see :mod:`linemark.backend.kalman`) with their
    slopes' variances ``var_beta`` (N,) (P[3, 3]), ``axis_u`` (N,) bool (True: axis 'u'), ``support`` (N,) bool
    the tracks that define the grid, ``target`` (N,) bool those that may be pulled -> (X' as N 4-tuples, (N,) bool
    which were pulled); the inputs are not modified. The module docstring gives the steps."""
    rows = [tuple(float(v) for v in r) for r in (X.tolist() if isinstance(X, np.ndarray) else X)]
    n = len(rows)
    out, pulled = list(rows), [False] * n
    finite = [math.isfinite(sum(r)) for r in rows]
    if n < 2 or not any(target):
        return out, pulled
    s = [-1.0 if u else 1.0 for u in axis_u]                     # phi = s * atan(beta) (mod 90 deg)
    gamma = [math.atan(r[3]) if ok else 0.0 for r, ok in zip(rows, finite, strict=True)]
    phi = [si * g for si, g in zip(s, gamma, strict=True)]
    w = []
    for r, pb, ok, sup in zip(rows, var_beta, finite, support, strict=True):
        var = float(pb) / (1.0 + r[3] * r[3]) ** 2 if ok else 0.0    # var(atan beta)
        w.append(1.0 / var if sup and ok and var > 0 else 0.0)
    if sum(1 for v in w if v > 0) < 2:
        return out, pulled
    tol = math.radians(tolerance_deg)
    w = grid_weights(phi, w, tol)
    zc, zs = _resultant(phi, w)
    W, nsup = sum(w), sum(1 for v in w if v > 0)
    std2 = math.radians(std_deg) ** 2
    for i in range(n):
        wi = w[i]
        if not (target[i] and finite[i]) or nsup - (wi > 0) < 1:
            continue
        ci, si_, Wi = zc - wi * math.cos(4 * phi[i]), zs - wi * math.sin(4 * phi[i]), W - wi
        if not Wi > 0:
            continue
        agree = math.hypot(ci, si_) / Wi                             # the other supports' grid
        delta = _wrap_quarter(math.atan2(si_, ci) / 4 - phi[i])
        if agree < min_agreement or abs(delta) > tol:
            continue
        cp, cq, th, b = rows[i]
        b_star = math.tan(gamma[i] + s[i] * delta)
        r = (std2 + 1.0 / (Wi * agree * agree)) * (1.0 + b_star * b_star) ** 2   # in beta units
        pb = float(var_beta[i])
        k = pb / (pb + r)
        t = (cp + (cq - th) * b) / (1.0 + b * b)                     # the centre's foot (anchor_center)
        step = k * (b_star - b)
        out[i] = (cp, cq, th - t * step, b + step)
        pulled[i] = True
    return out, pulled

"""The lot's grid as a prior on the tracked lines' slopes (beyond the paper).

A parking lot's painted lines run on one grid: the aisle's lane and median lines, the slot entrance and end
lines along it, the cross aisles across it. A short or partly hidden piece of paint is fitted a degree or more
off that grid, and the same bias repeats frame after frame (the same paint, the same occluder), so the line's own
Kalman filter cannot average it away. The other lines of the frame know the grid better. Per frame, after the
tracks' updates (:meth:`~linemark.backend.tracker.LineTracker.step`):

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
   measured): a Kalman update in the state re-expressed with the intercept at the centre's foot, Joseph form,
   then mapped back.

Angles: phi is the line's direction in the BEV measured from the v axis toward u, rad; a track on axis 'v' has
``phi = atan(beta)``, one on axis 'u' ``phi = pi / 2 - atan(beta)`` (the same mod 90 deg as ``-atan(beta)``).
"""

from __future__ import annotations

import math

import numpy as np


def grid_angle(phi: np.ndarray, weight: np.ndarray, tolerance_rad: float) -> tuple[float, float, float] | None:
    """The grid of lines at BEV angles ``phi`` (N,) rad with weights ``weight`` (N,) -> (grid angle rad in
    [-pi/4, pi/4), the weights' sum, the agreement: mean resultant length of ``4 phi`` in [0, 1]) of the
    two-round mean (:func:`grid_weights`), or None without any weight."""
    w = grid_weights(phi, weight, tolerance_rad)
    sw = float(w.sum())
    if not sw > 0:
        return None
    zz = (w * np.exp(4j * np.asarray(phi, np.float64))).sum()
    return float(np.angle(zz)) / 4, sw, float(abs(zz)) / sw


def grid_weights(phi: np.ndarray, weight: np.ndarray, tolerance_rad: float) -> np.ndarray:
    """The supports' weights (N,) for the grid's second round (module docstring, step 1): ``weight`` where the
    line at ``phi`` (N,) rad lies within ``2 * tolerance_rad`` of the first round's grid (the weighted mean of
    ``4 phi``), else 0; all 0 without any weight."""
    phi = np.asarray(phi, np.float64)
    w = np.asarray(weight, np.float64)
    if not len(w) or not w.sum() > 0:
        return np.zeros(len(w))
    g = float(np.angle((w * np.exp(4j * phi)).sum())) / 4
    return np.where(np.abs(_wrap_quarter(phi - g)) <= 2 * tolerance_rad, w, 0.0)


def _wrap_quarter(a: np.ndarray | float) -> np.ndarray | float:
    """Angles (rad) mod 90 deg into [-pi/4, pi/4)."""
    return (np.asarray(a) + math.pi / 4) % (math.pi / 2) - math.pi / 4


def pull_to_grid(X: np.ndarray, P: np.ndarray, axis_u: np.ndarray, support: np.ndarray, target: np.ndarray,
                 tolerance_deg: float, std_deg: float, min_agreement: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Line states ``X`` (N, 4) ``[c_p, c_q, theta, beta]`` with covariances ``P`` (N, 4, 4) (BEV px, see
    :mod:`linemark.backend.kalman`), ``axis_u`` (N,) bool (True: axis 'u'), ``support`` (N,) bool the tracks that
    define the grid, ``target`` (N,) bool those that may be pulled -> (X', P', (N,) bool which were pulled); the
    inputs are not modified. The module docstring gives the steps."""
    X = np.array(X, np.float64).reshape(-1, 4)
    P = np.array(P, np.float64).reshape(-1, 4, 4)
    n = len(X)
    pulled = np.zeros(n, bool)
    sup, tgt = np.asarray(support, bool) & np.isfinite(X).all(axis=1), np.asarray(target, bool)
    if n == 0 or sup.sum() < 2 or not tgt.any():
        return X, P, pulled
    s = np.where(np.asarray(axis_u, bool), -1.0, 1.0)            # phi = s * atan(beta) (mod 90 deg)
    beta = X[:, 3]
    gamma = np.arctan(beta)
    phi = s * gamma
    var = P[:, 3, 3] / (1.0 + beta * beta) ** 2                    # var(atan beta)
    tol = math.radians(tolerance_deg)
    w = grid_weights(phi, np.where(sup & (var > 0), 1.0 / np.where(var > 0, var, 1.0), 0.0), tol)
    z = w * np.exp(4j * phi)
    Z, W, nsup = z.sum(), float(w.sum()), np.count_nonzero(w)
    # each target's grid from the other supports (its own estimate left out)
    Zi, Wi = Z - z, W - w
    others = nsup - (w > 0) >= 1
    ok = tgt & np.isfinite(X).all(axis=1) & others & (Wi > 0)
    agree = np.abs(Zi) / np.where(ok, Wi, 1.0)
    delta = _wrap_quarter(np.angle(Zi) / 4 - phi)
    ok &= (agree >= min_agreement) & (np.abs(delta) <= tol)
    i = ok.nonzero()[0]
    if not len(i):
        return X, P, pulled
    b_star = np.tan(gamma[i] + s[i] * delta[i])
    r = (math.radians(std_deg) ** 2 + 1.0 / (Wi[i] * agree[i] ** 2)) * (1.0 + b_star * b_star) ** 2   # beta units
    X[i], P[i] = turn_about_centre(X[i], P[i], b_star, r)
    pulled[i] = True
    return X, P, pulled


def turn_about_centre(X: np.ndarray, P: np.ndarray, b_star: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States (M, 4) and covariances (M, 4, 4) after a measurement ``b_star`` (M,) of their slopes with variances
    ``r`` (M,), the intercept at each centre's foot on its line held (module docstring, step 3). In the state with
    the intercept taken at the foot t (theta_c = theta + t beta) the update has the gain k = P_bb / (P_bb + r) on
    the slope alone; mapped back, that is the gain G = k (0, 0, -t, 1) on the slope's innovation, and the Joseph
    form ``P' = (I - G h) P (I - G h)^T + r G G^T`` with h = (0, 0, 0, 1)."""
    cp, cq, th, b = X.T
    t = (cp + (cq - th) * b) / (1.0 + b * b)                     # the centre's foot (anchor_center)
    k = P[:, 3, 3] / (P[:, 3, 3] + r)
    G = np.zeros((len(X), 4))
    G[:, 2], G[:, 3] = -t * k, k
    innov = b_star - b
    X2 = X + G * innov[:, None]
    I_Gh = np.broadcast_to(np.eye(4), P.shape).copy()
    I_Gh[:, :, 3] -= G
    P2 = I_Gh @ P @ I_Gh.transpose(0, 2, 1) + r[:, None, None] * G[:, :, None] * G[:, None, :]
    return X2, 0.5 * (P2 + P2.transpose(0, 2, 1))

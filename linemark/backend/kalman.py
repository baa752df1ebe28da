"""The line state of the temporal-consistency filter (paper §3.3.2) and its pure functions.

State (4,) in *centred line coordinates* of the BEV, pixels: ``x = [c_p, c_q, theta, beta]``:
the centre point c = (c_p, c_q), the intercept theta and the slope beta of the line
``q = beta * p + theta``. Which BEV axis is p depends on the track's ``axis``:

* ``axis = "v"`` (lines within 45 deg of the heading, the paper's form): p = v - ego_v, q = u - ego_u,
  i.e. ``u = beta * (v - ego_v) + (theta + ego_u)`` = the :class:`~linemark.structures.LineDetections`
  slope and intercept;
* ``axis = "u"`` (lines closer to perpendicular): p = u - ego_u, q = v - ego_v.

Prediction from odometry: with ``T_curr_prev`` (ego motion, yaw psi, translation t), centred BEV
points move by ``(p', q') = R(psi_e) (p, q) - tau`` (psi_e = psi, tau = (t_x, t_y)/m for axis v;
psi_e = -psi, tau = (t_y, t_x)/m for axis u); the slope by ``beta' = tan(atan(beta) + psi_e)``.
:func:`predict_state` returns the new state and its Jacobian F (EKF-style prediction; the update is
linear, H = I, done by filterpy). A track whose slope passes |beta| > 1 switches axis (:func:`switch_axis`).

Inconsistency (paper eq. 4): ``sigma = l1 ||c - c~|| + l2 |theta - theta~| + l3 |beta - beta~|`` with
``c~`` the point of the predicted line nearest the measured centre: the visible extent slides along a
line as the car moves, so only the across-line offset of the centre is a property of the landmark.
"""

from __future__ import annotations

import math

import numpy as np

from linemark.geometry.bev import BevSpec

AXES = ("v", "u")


def choose_axis(heading_rad: float) -> str:
    """'v' for lines within 45 deg of the ego x axis, else 'u'."""
    return "v" if abs(heading_rad) <= np.pi / 4 else "u"


def measurement(center_m: np.ndarray, heading_rad: float, axis: str, spec: BevSpec) -> np.ndarray:
    """A detection (centre (2,) ego m, heading rad) -> state-space measurement z (4,) for ``axis``."""
    return np.array(measurement_f(float(center_m[0]), float(center_m[1]), float(heading_rad), axis, spec.m_per_px))


def measurement_f(cx: float, cy: float, heading_rad: float, axis: str, m_per_px: float
                  ) -> tuple[float, float, float, float]:
    """:func:`measurement` on plain floats (centre ``cx, cy`` ego m) -> z as a tuple."""
    # BEV of the centre relative to the ego pixel: (u - ego_u, v - ego_v) = (-y/m, -x/m)
    du_c, dv_c = -cy / m_per_px, -cx / m_per_px
    du, dv = -math.sin(heading_rad), -math.cos(heading_rad)     # BEV direction of the heading
    if axis == "v":
        p, q, dp, dq = dv_c, du_c, dv, du
    else:
        p, q, dp, dq = du_c, dv_c, du, dv
    beta = dq / dp if abs(dp) > 1e-12 else math.copysign(1e12, dq)
    return p, q, q - beta * p, beta


def motion_2d(T_curr_prev: np.ndarray) -> tuple[float, np.ndarray]:
    """(4, 4) ego motion -> (yaw psi, translation t (2,) m) of its ground-plane part."""
    return float(np.arctan2(T_curr_prev[1, 0], T_curr_prev[0, 0])), np.asarray(T_curr_prev[:2, 3], np.float64)


def _move_line(cp: float, cq: float, theta: float, beta: float, c: float, s: float, tau0: float, tau1: float):
    """One line state moved by a rotation (c, s) and a translation (tau0, tau1) in centred BEV pixels
    -> (x' 4-tuple, F 4x4 nested tuples). Scalar math: this runs once per track and frame, where
    numpy's per-call cost would dominate."""
    denom = c - s * beta
    if abs(denom) < 1e-9:
        denom = 1e-9
    beta2 = (s + c * beta) / denom
    p0, q0 = -s * theta - tau0, c * theta - tau1
    theta2 = q0 - beta2 * p0
    dbeta = (1 + beta2 * beta2) / (1 + beta * beta)
    return ((c * cp - s * cq - tau0, s * cp + c * cq - tau1, theta2, beta2),
            ((c, -s, 0.0, 0.0), (s, c, 0.0, 0.0), (0.0, 0.0, c + beta2 * s, -p0 * dbeta), (0.0, 0.0, 0.0, dbeta)))


def _ego_motion_terms(psi: float, t_m: np.ndarray, axis_u: bool, m_per_px: float) -> tuple[float, float, float, float]:
    """(cos, sin, tau0, tau1) of the ego motion on a line's axis: psi_e = psi (v) / -psi (u);
    tau = (t_x, t_y) / m (v) / (t_y, t_x) / m (u). Centred BEV coordinates are -ego/m, so the
    translation enters :func:`_move_line` with a minus sign."""
    t0, t1 = float(t_m[0]) / m_per_px, float(t_m[1]) / m_per_px
    if axis_u:
        return math.cos(-psi), math.sin(-psi), t1, t0
    return math.cos(psi), math.sin(psi), t0, t1


def predict_state(x: np.ndarray, psi: float, t_m: np.ndarray, axis: str, m_per_px: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Move the line state by the ego motion (points p_curr = R(psi) p_prev + t) -> (x' (4,), F (4, 4))."""
    x2, F = _move_line(*(float(v) for v in x), *_ego_motion_terms(psi, t_m, axis == "u", m_per_px))
    return np.array(x2), np.array(F)


def _hold_heading(x2: tuple, F: tuple) -> tuple[tuple, tuple]:
    """A line that is parallel to the ego heading by definition (the virtual stationary-vehicle boundary
    line, axis 'v'): after the world-fixed move of its centre, the line is re-set through the moved centre
    with slope 0 (theta' = c_q', beta' = 0); F's last two rows follow (d theta' = d c_q', d beta' = 0)."""
    cp, cq = x2[0], x2[1]
    return (cp, cq, cq, 0.0), (F[0], F[1], F[1], (0.0, 0.0, 0.0, 0.0))


def predict_states(x: np.ndarray, psi: float, t_m: np.ndarray, axis_u: np.ndarray, m_per_px: float,
                   ego_parallel: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`predict_state` of N tracks at once: ``x`` (N, 4), ``axis_u`` (N,) bool (True: axis 'u')
    -> (x' (N, 4), F (N, 4, 4)); row i equals ``predict_state(x[i], ..., 'u' if axis_u[i] else 'v', ...)``
    (the same float operations; two arrays at the end: a frame has a handful of tracks).

    ``ego_parallel`` (N,) bool marks lines defined parallel to the ego heading (the stationary-vehicle
    boundary line, paper §3.2.3): the cars under them are fixed in the world, so the centre moves with the
    ego motion, but the line keeps the ego's heading (:func:`_hold_heading`); such tracks are on axis 'v'.
    """
    x = np.asarray(x, np.float64).reshape(-1, 4)
    on_v = _ego_motion_terms(psi, t_m, False, m_per_px)
    on_u = _ego_motion_terms(psi, t_m, True, m_per_px)
    par = [False] * len(x) if ego_parallel is None else np.asarray(ego_parallel, bool).reshape(len(x)).tolist()
    xs, fs = [], []
    for row, u, hold in zip(x.tolist(), np.asarray(axis_u, bool).reshape(len(x)).tolist(), par, strict=True):
        x2, F = _move_line(*row, *(on_u if u else on_v))
        if hold and not u:
            x2, F = _hold_heading(x2, F)
        xs.append(x2)
        fs.append(F)
    return np.array(xs, np.float64).reshape(-1, 4), np.array(fs, np.float64).reshape(-1, 4, 4)


def switch_axis(x: np.ndarray, P: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, str]:
    """Re-express the state in the other axis (p <-> q): q = b p + th  <=>  p = q / b - th / b."""
    cp, cq, th, b = x
    x2 = np.array([cq, cp, -th / b, 1.0 / b])
    J = np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, -1 / b, th / b**2], [0, 0, 0, -1 / b**2]], np.float64)
    return x2, J @ P @ J.T, ("u" if axis == "v" else "v")


def anchor_center(z: np.ndarray, x_pred: np.ndarray) -> np.ndarray:
    """The point of the predicted line (theta~, beta~) nearest the measured centre (z[0], z[1])."""
    th, b = float(x_pred[2]), float(x_pred[3])
    n = math.hypot(1.0, b)
    t = (float(z[0]) + (float(z[1]) - th) * b) / (n * n)
    return np.array([t, th + t * b])


def inconsistency(z: np.ndarray, x_pred: np.ndarray, lambdas: tuple[float, float, float]) -> float:
    """sigma (px) of measurement ``z`` against the predicted state ``x_pred`` (paper eq. 4)."""
    return inconsistency_f(float(z[0]), float(z[1]), float(z[2]), float(z[3]), float(x_pred[2]), float(x_pred[3]), lambdas)


def inconsistency_f(zp: float, zq: float, zth: float, zb: float, th: float, b: float,
                    lambdas: tuple[float, float, float]) -> float:
    """:func:`inconsistency` on plain floats (measurement ``zp, zq, zth, zb``, predicted ``th, b``)."""
    across = abs(zq - b * zp - th) / math.hypot(1.0, b)     # ||c - c~||: distance to the predicted line
    return lambdas[0] * across + lambdas[1] * abs(zth - th) + lambdas[2] * abs(zb - b)


def state_to_line(x: np.ndarray, axis: str, spec: BevSpec) -> tuple[np.ndarray, np.ndarray]:
    """State -> (point (2,) BEV px (u, v): the centre's foot on the line, unit BEV direction (2,))."""
    cp, cq, th, b = (float(v) for v in x)
    n = math.hypot(1.0, b)
    t = (cp + (cq - th) * b) / (n * n)          # anchor_center(x, x): the foot of the centre on the line
    fp, fq = t, th + t * b
    if axis == "v":
        point = np.array([fq + spec.ego_u, fp + spec.ego_v])
        du, dv = -b, -1.0
    else:
        point = np.array([fp + spec.ego_u, fq + spec.ego_v])
        du, dv = 1.0, b
    nd = math.sqrt(du * du + dv * dv)           # = np.linalg.norm
    return point, np.array([du / nd, dv / nd])

"""Line state functions (linemark/backend/kalman.py)."""

import numpy as np
import pytest
from _backend_helpers import SPEC, dets_from_ego

from linemark.backend.kalman import (
    choose_axis,
    inconsistency,
    measurement,
    predict_state,
    state_to_line,
    switch_axis,
)
from linemark.geometry.transforms import se2_to_T


def _z(seg, axis):
    d = dets_from_ego([seg])
    return measurement(d.center_m[0], d.heading_rad[0], axis, SPEC), d


def test_measurement_axis_v_matches_detection_slope_intercept():
    z, d = _z((2, (-5, 2.0), (5, 2.5)), "v")
    assert z[3] == pytest.approx(d.slope_px_per_px[0])
    assert z[2] + SPEC.ego_u == pytest.approx(d.intercept_px[0])


@pytest.mark.parametrize("axis,seg", [("v", (2, (-5, 2.0), (5, 3.0))), ("u", (2, (3.0, -5), (2.0, 5)))])
@pytest.mark.parametrize("motion", [(0.3, 0.05, 0.02), (1.0, -0.2, -0.1), (0.0, 0.0, 0.0)])
def test_prediction_equals_transformed_line(axis, seg, motion):
    z_prev, _ = _z(seg, axis)
    T_prev_curr = se2_to_T(*motion)           # ego moved by `motion` (in the previous ego frame)
    T_curr_prev = np.linalg.inv(T_prev_curr)
    t, a, b = seg
    pa = T_curr_prev @ np.array([a[0], a[1], 0, 1.0])
    pb = T_curr_prev @ np.array([b[0], b[1], 0, 1.0])
    z_true, _ = _z((t, tuple(pa[:2]), tuple(pb[:2])), axis)
    psi = np.arctan2(T_curr_prev[1, 0], T_curr_prev[0, 0])
    x2, F = predict_state(z_prev, psi, T_curr_prev[:2, 3], axis, SPEC.m_per_px)
    assert x2[2:] == pytest.approx(z_true[2:], abs=1e-9)
    assert x2[:2] == pytest.approx(z_true[:2], abs=1e-9)       # the segment centre moves rigidly
    # Jacobian against finite differences
    eps = 1e-6
    num = np.zeros((4, 4))
    for k in range(4):
        dx = np.zeros(4)
        dx[k] = eps
        num[:, k] = (predict_state(z_prev + dx, psi, T_curr_prev[:2, 3], axis, SPEC.m_per_px)[0] - x2) / eps
    assert F == pytest.approx(num, abs=1e-4)


def test_switch_axis_roundtrip_and_same_line():
    x = np.array([10.0, -20.0, 30.0, 1.5])
    P = np.diag([1.0, 2.0, 3.0, 0.1])
    x2, P2, ax2 = switch_axis(x, P, "v")
    assert ax2 == "u"
    x3, P3, ax3 = switch_axis(x2, P2, "u")
    assert ax3 == "v" and x3 == pytest.approx(x) and P3 == pytest.approx(P)
    p1, d1 = state_to_line(x, "v", SPEC)
    p2, d2 = state_to_line(x2, "u", SPEC)
    assert abs(d1 @ d2) == pytest.approx(1.0)
    rel = p2 - p1
    assert abs(rel[0] * d1[1] - rel[1] * d1[0]) < 1e-9       # p2 lies on line 1


def test_sigma_zero_for_same_line_and_ignores_along_line_shift():
    z, _ = _z((2, (-5, 2.0), (5, 2.0)), "v")
    z_shift, _ = _z((2, (-3, 2.0), (7, 2.0)), "v")
    assert inconsistency(z, z, (1, 1, 1)) == pytest.approx(0)
    assert inconsistency(z_shift, z, (1, 1, 1)) == pytest.approx(0, abs=1e-9)
    z_off, _ = _z((2, (-5, 2.3), (5, 2.3)), "v")
    # 0.3 m = 10 px across: centre term 10 px + intercept term 10 px
    assert inconsistency(z_off, z, (1, 1, 1)) == pytest.approx(20.0, abs=1e-6)
    assert inconsistency(z_off, z, (0, 1, 0)) == pytest.approx(10.0, abs=1e-6)


def test_choose_axis():
    assert choose_axis(0.1) == "v" and choose_axis(1.2) == "u" and choose_axis(-1.2) == "u"

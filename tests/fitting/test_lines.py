"""FittedLine -> LineDetections conversion (linemark/fitting/lines.py)."""

import numpy as np
import pytest

from linemark.fitting.lines import FittedLine, fit_u_of_v, line_from_u_of_v, to_detections
from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType


def test_fit_u_of_v_exact():
    v = np.arange(10.0)
    a, c = fit_u_of_v(3 + 0.5 * v, v)
    assert a == pytest.approx(0.5) and c == pytest.approx(3)


def test_parametrisations_agree_with_bev_spec():
    spec = BevSpec()
    a, c = 0.1, 200.0                       # u = 0.1 v + 200
    p, d = line_from_u_of_v(a, c, 100.0)
    det = to_detections([FittedLine(LandmarkType.LANE, p, d, -50, 50)], spec)
    assert det.slope_px_per_px[0] == pytest.approx(a)
    assert det.intercept_px[0] == pytest.approx(a * spec.ego_v + c)
    # ego: y = tan(h) x + lateral must pass through the ego point of any BEV pixel on the line
    for v in (0.0, 300.0, 599.0):
        x, y, _ = spec.bev_px_to_ego(np.array([a * v + c, v]))
        assert y == pytest.approx(np.tan(det.heading_rad[0]) * x + det.lateral_m[0])
    assert det.heading_rad[0] > 0       # u grows downwards -> y shrinks backwards -> turning left
    ends = spec.ego_to_bev_px(det.extent_m[0])
    assert np.allclose(ends, [p + -50 * d, p + 50 * d])


def test_perpendicular_line_has_nan_slope_but_heading_pi_half():
    spec = BevSpec()
    det = to_detections([FittedLine(LandmarkType.LANE, np.array([240.0, 100.0]), np.array([1.0, 0.0]), -10, 10)], spec)
    assert np.isnan(det.slope_px_per_px[0]) and np.isnan(det.lateral_m[0])
    assert det.heading_rad[0] == pytest.approx(np.pi / 2)
    assert det.center_m[0, 0] == pytest.approx((spec.ego_v - 100) * spec.m_per_px)


def test_heading_range():
    spec = BevSpec()
    for ang in np.linspace(-np.pi, np.pi, 37):
        d = np.array([np.cos(ang), np.sin(ang)])
        h = to_detections([FittedLine(LandmarkType.LANE, np.zeros(2), d, 0, 1)], spec).heading_rad[0]
        assert -np.pi / 2 < h <= np.pi / 2 + 1e-12

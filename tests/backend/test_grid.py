"""The lot's grid as a prior on the tracked lines' slopes (linemark/backend/grid.py) and its use in the tracker."""

import math

import numpy as np
import pytest
from _backend_helpers import SPEC, dets_from_ego, pose

from linemark.backend import BackendConfig, LineTracker
from linemark.backend.grid import grid_weights, pull_to_grid
from linemark.errors import ConfigError
from linemark.landmarks import LandmarkType

TOL, STD, AGREE = 5.0, 0.3, 0.9


def state(deg: float, axis_u: bool = False, centre=(40.0, 10.0), var_beta: float = 1e-4):
    """A line state at BEV angle ``deg`` (from the v axis toward u) through the centre (p, q), axis 'v' or
    'u', with a diagonal covariance whose slope variance is ``var_beta``."""
    gamma = math.radians(90.0 - deg if axis_u else deg)        # phi = pi/2 - atan(beta) on axis 'u'
    b = math.tan(gamma)
    cp, cq = centre
    x = np.array([cp, cq, cq - b * cp, b])
    return x, np.diag([4.0, 4.0, 4.0, var_beta])


def stack(*states):
    """-> (X (N, 4), the slopes' variances (N,))."""
    return np.array([s[0] for s in states]), [float(s[1][3, 3]) for s in states]


def test_grid_weights_agree_along_and_across_and_drop_an_angled_divider():
    # lines along and across the grid agree mod 90 deg: all kept
    assert grid_weights(np.radians([2.0, 92.0, -88.0]), [1.0, 2.0, 3.0], math.radians(TOL)) == [1.0, 2.0, 3.0]
    # a slot divider 30 deg off is out of the second round
    assert grid_weights(np.radians([0.0, 0.0, 30.0]), [1.0, 1.0, 1.0], math.radians(TOL)) == [1.0, 1.0, 0.0]
    assert grid_weights([0.0, 0.0], [0.0, 0.0], 0.1) == [0.0, 0.0]


def test_an_uncertain_line_is_turned_to_the_grid_about_its_centre():
    X, P = stack(state(0.0), state(90.0, axis_u=True, centre=(-30.0, 60.0)), state(3.0, var_beta=1e-2))
    X2, pulled = pull_to_grid(X, P, [False, True, False], [True, True, False], [True] * 3, TOL, STD, AGREE)
    X2 = np.array(X2)
    assert pulled == [True, True, True]
    # the uncertain one ends within 0.1 deg of the grid (0), from 3 deg
    assert math.degrees(math.atan(X2[2, 3])) == pytest.approx(0.0, abs=0.1)
    # its line still passes through its centre's foot: q at p = c_p unchanged
    cp, cq = X[2, :2]
    foot = (cp + (cq - X[2, 2]) * X[2, 3]) / (1 + X[2, 3] ** 2)
    q_before = X[2, 2] + X[2, 3] * foot
    assert X2[2, 2] + X2[2, 3] * foot == pytest.approx(q_before, abs=1e-9)
    # the gain is the slope's variance against the grid's: r = (0.3 deg)^2 + 1 / (sum of the supports' precision)
    k = 1e-2 / (1e-2 + (math.radians(STD) ** 2 + 1 / (2 / 1e-4)) * (1 + X2[2, 3] ** 2) ** 2)
    assert math.atan(X2[2, 3]) == pytest.approx((1 - k) * math.radians(3.0), rel=0.02)
    # the precise supports hardly move (each other's grid is theirs)
    assert np.allclose(X2[:2], X[:2], atol=1e-9)
    # the inputs are untouched
    assert math.degrees(math.atan(X[2, 3])) == pytest.approx(3.0)


def test_a_line_on_axis_u_is_pulled_to_the_grid_across():
    X, P = stack(state(1.0), state(1.0, centre=(-50.0, -40.0)), state(93.0, axis_u=True, var_beta=1e-2))
    X2, pulled = pull_to_grid(X, P, [False, False, True], [True, True, False], [True] * 3, TOL, STD, AGREE)
    assert pulled[2]
    assert 90.0 - math.degrees(math.atan(X2[2][3])) == pytest.approx(91.0, abs=0.1)


def test_off_grid_lines_and_disagreeing_supports_are_left_alone():
    # 10 deg off: beyond the tolerance (an angled row's divider)
    X, P = stack(state(0.0), state(0.0, centre=(0.0, -60.0)), state(10.0, var_beta=1e-2))
    X2, pulled = pull_to_grid(X, P, [False] * 3, [True, True, False], [True] * 3, TOL, STD, AGREE)
    assert not pulled[2] and X2[2] == tuple(X[2])
    # supports that disagree (0 and 9 deg: agreement cos(18 deg) = 0.95) give no grid at 0.99
    X, P = stack(state(0.0), state(9.0, centre=(0.0, -60.0)), state(4.0, var_beta=1e-2))
    _, pulled = pull_to_grid(X, P, [False] * 3, [True, True, False], [True] * 3, TOL, STD, 0.99)
    assert not any(pulled)
    # a lone support defines no grid for anything
    _, pulled = pull_to_grid(X, P, [False] * 3, [True, False, False], [True] * 3, TOL, STD, AGREE)
    assert not any(pulled)


def _lot_frame(k: int, short_deg: float):
    """Frame k of a drive along x at 0.2 m per frame: two long parking lines along the aisle (the visible part of
    lines along x) and a short median piece at world x = 6 m whose every fit is ``short_deg`` off (a biased
    fragment, as the same paint behind the same occluder), all in ego metres."""
    x = k * 0.2
    a = math.radians(short_deg)
    cx = 6.0 - x
    segs = [(1, (-8.0, 3.0), (8.0, 3.0)), (1, (-8.0, -3.0), (8.0, -3.0)),
            (3, (cx - 1.5 * math.cos(a), -5.0 - 1.5 * math.sin(a)), (cx + 1.5 * math.cos(a), -5.0 + 1.5 * math.sin(a)))]
    return dets_from_ego(segs), pose(x)


@pytest.mark.parametrize("std,expect_pulled", [(0.0, False), (0.3, True)])
def test_tracker_pulls_a_biased_fragment_to_the_lots_grid(std, expect_pulled):
    tr = LineTracker(SPEC, BackendConfig(grid_std_deg=std))
    for k in range(30):
        d, T = _lot_frame(k, 3.0)
        out = tr.step(d, T, k * 0.1)
    f = out.filtered
    med = f.type == int(LandmarkType.MEDIAN)
    assert med.sum() == 1
    ang = abs(math.degrees(float(f.heading_rad[med][0])))
    if expect_pulled:
        assert ang < 0.3
    else:
        assert ang == pytest.approx(3.0, abs=0.3)
    # the parking lines stay on the grid and where they are
    park = f.type == int(LandmarkType.PARKING)
    assert sorted(np.round(f.lateral_m[park], 2).tolist()) == [-3.0, 3.0]


@pytest.mark.parametrize("field,value", [("grid_std_deg", -1.0), ("grid_std_deg", float("nan")),
                                         ("grid_tolerance_deg", 0.0), ("grid_tolerance_deg", 45.0),
                                         ("grid_min_agreement", 1.5)])
def test_grid_fields_are_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        BackendConfig(**{field: value})


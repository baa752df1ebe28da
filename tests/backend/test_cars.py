"""Parked cars as static ground points (linemark/backend/cars.py) and the boundary lines drawn through them."""

import numpy as np
import pytest
from _backend_helpers import SPEC, pose

from linemark.backend import BackendConfig, LineTracker
from linemark.backend.cars import ParkedCarFilter
from linemark.fitting import FittingConfig, to_detections
from linemark.fitting.boundary import boundary_from_cars
from linemark.geometry.transforms import inv_T
from linemark.structures import LineDetections

HALF_WIDTH = 0.95


def ego_cars(T_world_ego, cars_world):
    T = inv_T(T_world_ego)
    c = np.asarray(cars_world, float)
    return c @ T[:2, :2].T + T[:2, 3]


def rule(cars, var_m2=None):
    return to_detections(boundary_from_cars(cars, SPEC, HALF_WIDTH, FittingConfig(), var_m2), SPEC)


def test_static_cars_are_averaged_while_the_ego_moves_and_turns():
    rng = np.random.default_rng(1)
    cars_world = [(3.0, 4.0), (6.0, 4.1), (4.0, -3.5)]
    f = ParkedCarFilter(BackendConfig(car_meas_std_m=0.2, car_proc_std_m=0.005))
    T_prev, raw_err, flt_err = None, [], []
    for k in range(40):
        T = pose(0.1 * k, 0.02 * k, np.deg2rad(1.0 * k))
        if T_prev is not None:
            f.predict(inv_T(T) @ T_prev)
        true = ego_cars(T, cars_world)
        z = true + rng.normal(0, 0.2, true.shape)
        out = f.update(z)
        if k >= 10:
            raw_err.append(np.abs(z - true).mean())
            flt_err.append(np.abs(out - true).mean())
        T_prev = T
    assert len(f) == 3 and f.hits.min() == 40
    assert np.mean(flt_err) < 0.4 * np.mean(raw_err)


def test_new_cars_start_tracks_and_unseen_cars_die():
    f = ParkedCarFilter(BackendConfig(car_max_misses=2, car_gate_m=1.0))
    f.update(np.array([[3.0, 4.0]]))
    out = f.update(np.array([[3.1, 4.0], [9.0, -4.0]]))     # the first car again, a new one 10 m away
    assert len(f) == 2 and out[1].tolist() == [9.0, -4.0]
    assert 3.0 < out[0, 0] < 3.1                             # a weighted mean of the two measurements
    for _ in range(3):                                       # only the new car is seen from now on
        f.update(np.array([[9.0, -4.0]]))
    assert len(f) == 1 and f.xy[0].tolist() == pytest.approx([9.0, -4.0])


def test_given_variances_are_the_measurement_noise():
    f = ParkedCarFilter(BackendConfig(car_meas_std_m=0.3, car_bias_share=0.33))
    f.update(np.array([[3.0, 4.0], [3.0, -4.0]]), var_m2=np.array([0.04, 0.36]))
    assert f.var.tolist() == pytest.approx([0.04, 0.36])
    # a second look: the car with the precise first measurement moves less towards a poor second one
    out = f.update(np.array([[3.0, 5.0], [3.0, -3.0]]), var_m2=np.array([0.36, 0.04]))
    assert out[0, 1] == pytest.approx(4.0 + 0.04 / 0.40)
    assert out[1, 1] == pytest.approx(-4.0 + 0.36 / 0.40)
    # the reported variances: the filtered one, plus the bias share of each car's best measurement (0.04 for both)
    assert f.var.tolist() == pytest.approx([0.04 * 0.36 / 0.40] * 2)
    assert f.out_var.tolist() == pytest.approx([0.04 * 0.36 / 0.40 + f.config.car_bias_share * 0.04] * 2)
    # without variances: car_meas_std_m, growing beyond car_noise_ref_m (4 m): a car at 8 m has twice the std
    g = ParkedCarFilter(BackendConfig(car_meas_std_m=0.3, car_noise_ref_m=4.0))
    g.update(np.array([[0.0, 3.0], [0.0, 8.0]]))
    assert g.var.tolist() == pytest.approx([0.09, 0.36])


def test_tracker_publishes_boundary_lines_from_the_filtered_cars():
    rng = np.random.default_rng(2)
    cars_world = [(-2.0, 4.0), (2.0, 4.0), (0.0, -3.0)]
    tr = LineTracker(SPEC, BackendConfig(car_meas_std_m=0.15))
    ids, raw_err, flt_err = set(), [], []
    for k in range(30):
        T = pose(0.0)
        cars = ego_cars(T, cars_world) + rng.normal(0, 0.15, (3, 2))
        o = tr.step(rule(cars), T, 0.1 * k, cars_m=cars, boundary_rule=rule)
        assert not tr.tracks                                 # no line track of the boundary type
        assert len(o.filtered) == 2 and np.all(np.isfinite(o.raw.sigma))
        ids |= set(o.filtered.track_id.tolist())
        left = o.filtered.lateral_m > 0
        if k >= 10:
            flt_err.append(abs(o.filtered.lateral_m[left][0] - 4.0))
            raw_err.append(abs(o.raw.lateral_m[o.raw.lateral_m > 0][0] - 4.0))
    assert len(ids) == 2                                     # one id per side, stable
    assert np.mean(flt_err) < 0.5 * np.mean(raw_err)


def test_boundary_from_cars_takes_a_nearer_row_at_once_and_drops_an_empty_side():
    tr = LineTracker(SPEC)
    row = ego_cars(pose(0.0), [(-2.0, 5.0), (2.0, 5.0)])
    for k in range(5):
        tr.step(rule(row), pose(0.0), 0.1 * k, cars_m=row, boundary_rule=rule)
    nearer = np.vstack([row, [[0.0, 3.6]]])                  # a car parked 1.4 m nearer: the line jumps
    o = tr.step(rule(nearer), pose(0.0), 0.5, cars_m=nearer, boundary_rule=rule)
    assert o.filtered.lateral_m.tolist() == pytest.approx([3.6], abs=1e-9)
    o = tr.step(LineDetections.empty(), pose(0.0), 0.6, cars_m=np.zeros((0, 2)), boundary_rule=rule)
    assert len(o.filtered) == 0 and any("no parked car" in e for e in o.events)


def test_the_row_offset_is_the_inverse_variance_weighted_mean_of_its_cars():
    cars = np.array([[-2.0, 4.0], [2.0, 4.6]])               # one row (0.6 m apart, within the 1 m tolerance)
    plain = boundary_from_cars(cars, SPEC, HALF_WIDTH, FittingConfig())
    weighted = boundary_from_cars(cars, SPEC, HALF_WIDTH, FittingConfig(), np.array([0.01, 0.09]))
    lat = [SPEC.bev_px_to_ego(ln.point_px[None])[0, 1] for ln in (plain[0], weighted[0])]
    assert lat[0] == pytest.approx(4.3)
    assert lat[1] == pytest.approx((4.0 / 0.01 + 4.6 / 0.09) / (1 / 0.01 + 1 / 0.09))


def test_a_car_seen_for_the_first_time_moves_the_line_less_than_one_seen_often():
    old = np.array([[-1.0, 3.0]])
    both = np.array([[-1.0, 3.0], [1.0, 3.6]])               # a second car of the row enters the view (< 4 m away)
    lat = {}
    for weighted in (True, False):
        tr = LineTracker(SPEC, BackendConfig(boundary_weighted=weighted, car_bias_share=0.0))
        for k in range(20):
            tr.step(rule(old), pose(0.0), 0.1 * k, cars_m=old, boundary_rule=rule)
        o = tr.step(rule(both), pose(0.0), 2.0, cars_m=both, boundary_rule=rule)
        lat[weighted] = float(o.filtered.lateral_m[0])
        assert tr.cars.out_var[1] == pytest.approx(0.30 ** 2)      # the new car: one measurement's variance
        assert tr.cars.out_var[0] < 0.30 ** 2 / 10                  # the old one: averaged over 21 frames
    assert lat[False] == pytest.approx(3.3)
    # weights 1 / (var + floor^2): the old car's variance is floored at 0.1 m (odometry drift)
    assert 3.0 < lat[True] < 3.1
    # (the shipped bias share needs a key-point noise model's variances: without them it changes nothing)
    tr = LineTracker(SPEC, BackendConfig())
    for k in range(20):
        tr.step(rule(old), pose(0.0), 0.1 * k, cars_m=old, boundary_rule=rule)
    o = tr.step(rule(both), pose(0.0), 2.0, cars_m=both, boundary_rule=rule)
    assert float(o.filtered.lateral_m[0]) == pytest.approx(lat[True])


def test_without_cars_the_boundary_is_a_line_track_as_before():
    row = ego_cars(pose(0.0), [(-2.0, 5.0), (2.0, 5.0)])
    tr = LineTracker(SPEC, BackendConfig(boundary_from_cars=False))
    for k in range(3):
        o = tr.step(rule(row), pose(0.0), 0.1 * k, cars_m=row, boundary_rule=rule)
    assert len(tr.tracks) == 1 and len(o.filtered) == 1


def test_a_car_s_bias_is_not_averaged_away():
    # two cars of one row, each seen 30 times: one with precise key points (variance 0.12^2, the contact shadow),
    # one with poor ones (0.3^2); without a bias share both end near the 0.1 m floor and weigh the same
    cars = np.array([[-1.5, 3.0], [1.5, 3.3]])
    var = np.array([0.12 ** 2, 0.3 ** 2])
    lat = {}
    for share in (None, 0.0, 0.5):        # (None: the perception's share, and a perception without one has none)
        tr = LineTracker(SPEC, BackendConfig(car_bias_share=share))
        for k in range(30):
            o = tr.step(rule(cars), pose(0.0), 0.1 * k, cars_m=cars, boundary_rule=rule, cars_var_m2=var)
        lat[share] = float(o.filtered.lateral_m[0])
        # the filtered variances keep the share of each car's best measurement's
        assert tr.cars.out_var.tolist() == pytest.approx((tr.cars.var + (share or 0.0) * var).tolist())
        w = 1 / (tr.cars.out_var + 0.1 ** 2)
        assert lat[share] == pytest.approx((w @ cars[:, 1]) / w.sum(), abs=1e-3)
    assert 3.1 < lat[0.0] < 3.15                  # nearly the plain mean (3.15): both averaged to the floor
    assert lat[None] == lat[0.0]
    assert lat[0.5] < 3.08                        # the precise car counts three times as much
    # without the variances of a key-point noise model (ground truth, the noisy oracle) there is no bias
    f = ParkedCarFilter(BackendConfig(car_bias_share=0.5))
    for _ in range(3):
        f.update(cars)
    assert f.bias_var.tolist() == [0.0, 0.0] and f.out_var.tolist() == pytest.approx(f.var.tolist())


def test_car_fields_are_validated():
    with pytest.raises(Exception, match="car_gate_m"):
        BackendConfig(car_gate_m=0.0)
    with pytest.raises(Exception, match="car_bias_share"):
        BackendConfig(car_bias_share=1.5)
    with pytest.raises(Exception, match="car_max_misses"):
        BackendConfig(car_max_misses=-1)


def test_a_second_view_of_a_matched_car_updates_it_instead_of_starting_a_car():
    # two cameras see one car 0.4 m apart (beyond the 25 cm multi-view association): with car_merge_views the
    # second point updates the car matched by the first, no second car is born
    for merge, n_cars in ((True, 1), (False, 2)):
        f = ParkedCarFilter(BackendConfig(car_merge_views=merge))
        f.update(np.array([[3.0, 4.0]]))
        out = f.update(np.array([[3.05, 4.0], [3.0, 4.4]]))
        assert len(f) == n_cars
        if merge:
            assert out[0].tolist() == out[1].tolist()            # both report the one car's position
            assert 4.0 < f.xy[0, 1] < 4.4


def test_a_new_car_next_to_a_matched_one_is_not_merged_into_it():
    # a car appears 1.2 m from a tracked one (beyond car_merge_m): it is a car of its own, a second view within
    # car_merge_m is not
    f = ParkedCarFilter(BackendConfig(car_merge_views=True))
    f.update(np.array([[3.0, 4.0]]))
    f.update(np.array([[3.0, 4.0], [4.2, 4.0]]))
    assert len(f) == 2
    f.update(np.array([[3.0, 4.0], [4.2, 4.0], [3.5, 4.0]]))
    assert len(f) == 2

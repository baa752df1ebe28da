"""Ground-truth labelling: the stationary-vehicle boundary line (paper §3.1) on hand-made scenes,
the anti-aliasing-free BEV mask, polyline clipping, dashes."""

from __future__ import annotations

import numpy as np
import pytest

from linemark.data.ground_truth import GtVehicle
from linemark.data.labels import (
    VB_LEFT_ID,
    VB_RIGHT_ID,
    bev_mask,
    box_contact_pixels,
    clip_polyline,
    contact_point_m,
    fill_convex_exact,
    painted_lines,
    vehicle_boundary_lines,
)
from linemark.data.world import PaintStroke
from linemark.geometry.bev import BevSpec
from linemark.geometry.transforms import se2_to_T
from linemark.landmarks import LandmarkType, MaskClass

X_RANGE = (-9.0, 9.0)


def car(tid, x, y, yaw, parked=True, size=(4.6, 1.8, 1.5)):
    return GtVehicle(tid, [x, y, size[2] / 2], size, yaw, parked)


def by_id(lines):
    return {ln.instance_id: ln for ln in lines}


def test_perpendicular_row_on_the_left():
    # nose-in cars in perpendicular slots: lane-facing side is the rear bumper at y = 4.0 - 2.3 = 1.7.. per car
    cars = [car(i, x, 4.0 + dy, np.pi / 2) for i, (x, dy) in enumerate([(-5.0, 0.1), (-2.5, -0.1), (2.5, 0.0), (5.0, 0.2)])]
    lines = by_id(vehicle_boundary_lines(cars, X_RANGE))
    assert set(lines) == {VB_LEFT_ID}
    ln = lines[VB_LEFT_ID]
    assert ln.type == LandmarkType.VEHICLE_BOUNDARY and ln.width_m == 0.0
    mids = [4.0 + dy - 2.3 for dy in (0.1, -0.1, 0.0, 0.2)]
    np.testing.assert_allclose(ln.points_m[:, 1], np.mean(mids))  # parallel to the ego heading
    np.testing.assert_allclose(ln.points_m[:, 0], [-5.9, 5.9])     # spans the cars' lane-facing sides


def test_only_the_laterally_closest_row_counts_and_both_sides():
    near = [car(1, -3.0, -4.5, np.pi / 2), car(2, 0.0, -4.6, -np.pi / 2)]   # right side, facing the lane
    far = [car(3, -1.0, -14.0, np.pi / 2), car(4, 2.0, -12.0, np.pi / 2)]   # a row across the next aisle
    left = [car(5, 1.0, 3.2, 0.0, size=(4.5, 1.9, 1.5)), car(6, 7.0, 3.4, np.pi, size=(4.5, 1.9, 1.5))]  # parallel parking
    lines = by_id(vehicle_boundary_lines(near + far + left, X_RANGE, max_lateral_m=20.0))
    assert set(lines) == {VB_LEFT_ID, VB_RIGHT_ID}
    np.testing.assert_allclose(lines[VB_RIGHT_ID].points_m[:, 1], np.mean([-4.5 + 2.3, -4.6 + 2.3]))
    np.testing.assert_allclose(lines[VB_LEFT_ID].points_m[:, 1], np.mean([3.2 - 0.95, 3.4 - 0.95]))
    # from the first key point - pad to the last + pad (the shared rule of linemark.landmarks)
    np.testing.assert_allclose(lines[VB_LEFT_ID].points_m[:, 0], [1.0 - 0.9, 7.0 + 0.9])


def test_moving_cars_cars_in_the_ego_band_and_out_of_range_are_ignored():
    cars = [car(1, 3.0, 3.5, np.pi / 2, parked=False),   # moving: not a stationary boundary
            car(2, 8.0, 0.3, 0.0),                        # ahead in the ego's own lane
            car(3, 15.0, 4.0, np.pi / 2),                 # beyond the BEV range ahead
            car(4, 0.0, 30.0, np.pi / 2)]                 # too far sideways
    assert vehicle_boundary_lines(cars, X_RANGE) == []
    lines = vehicle_boundary_lines(cars + [car(5, -2.0, 4.2, -np.pi / 2)], X_RANGE)
    assert [ln.instance_id for ln in lines] == [VB_LEFT_ID]
    np.testing.assert_allclose(lines[0].points_m[:, 1], 4.2 - 2.3)


def test_angled_slots_use_the_lane_facing_edge_mid_point():
    yaw = np.deg2rad(60.0)
    c = car(1, 0.0, 5.0, yaw)
    fp = c.footprint_m()
    edge_mids = [(fp[k] + fp[(k + 1) % 4]) / 2 for k in range(4)]
    expected = min(edge_mids, key=lambda m: m[1])  # the edge facing the ego (lowest y on the left)
    ln = vehicle_boundary_lines([c], X_RANGE)[0]
    np.testing.assert_allclose(ln.points_m[0, 1], expected[1])


def test_contact_point_is_the_ego_facing_edge_middle():
    # perpendicular on the left: the facing edge is the car's rear (y = 3); angled on the right
    assert contact_point_m(car(1, 2.0, 5.3, np.pi / 2)) == pytest.approx([2.0, 3.0])
    assert contact_point_m(car(2, -1.0, -4.0, 0.0)) == pytest.approx([-1.0, -3.1])
    v = car(3, 0.0, -5.0, np.deg2rad(60))
    p = contact_point_m(v)
    # at 60 deg the short (front) edge faces the ego: its middle is half a length from the centre
    assert p[1] > -5.0 and abs(np.linalg.norm(p - v.center_m[:2]) - 0.5 * 4.6) < 1e-9


def test_box_contact_pixels_project_into_the_box_camera():
    from linemark.geometry.synthetic_rig import synthetic_rig
    from linemark.structures import VehicleBoxes

    rig = synthetic_rig((640, 480))
    cars = [car(7, 1.0, 4.0, 0.0)]
    vb = VehicleBoxes(np.zeros((2, 4)), np.ones(2), np.array([2, 0]), np.array([7, 99]))
    kp = box_contact_pixels(rig, vb, cars)
    want = rig["left"].project_ego(np.array([[1.0, 3.1, 0.0]]))[0]
    np.testing.assert_allclose(kp[0], want, atol=1e-3)
    assert np.isnan(kp[1]).all()                                 # no 3D box for track 99


def test_clip_polyline_to_box():
    box = (-9.0, 9.0, -7.2, 7.2)
    np.testing.assert_allclose(clip_polyline(np.array([[-20.0, 1.0], [20.0, 1.0]]), box), [[-9, 1], [9, 1]])
    np.testing.assert_allclose(clip_polyline(np.array([[0.0, 0.0], [0.0, 30.0]]), box), [[0, 0], [0, 7.2]])
    assert clip_polyline(np.array([[10.0, 0.0], [20.0, 0.0]]), box) is None


def test_mask_is_exactly_the_pixel_centres_inside_the_paint():
    spec = BevSpec(60, 50, 0.05)
    s = PaintStroke(1, LandmarkType.LANE, np.array([[-10.0, 0.013], [10.0, 0.913]]), width_m=0.15)
    m = bev_mask([s], np.eye(4), spec)
    grid = spec.pixel_grid_ego()[..., :2]
    a, b = s.points_w
    d = (b - a) / np.linalg.norm(b - a)
    rel = grid - a
    dist = np.abs(rel[..., 0] * d[1] - rel[..., 1] * d[0])
    expected = np.where(dist <= 0.075, MaskClass.LANE, 0)
    boundary = np.abs(dist - 0.075) < 1e-9
    assert (m[~boundary] == expected[~boundary]).all()
    assert m.sum() > 0 and set(np.unique(m)) == {0, int(MaskClass.LANE)}


def test_dashes_later_classes_win_and_pose_moves_paint():
    spec = BevSpec(100, 80, 0.1)
    dashed = PaintStroke(1, LandmarkType.LANE, np.array([[-5.0, 0.0], [5.0, 0.0]]), 0.2, dashed=True, dash_m=(1.0, 1.0))
    median = PaintStroke(2, LandmarkType.MEDIAN, np.array([[0.0, -3.0], [0.0, 3.0]]), 0.2, colour="yellow")
    m = bev_mask([median, dashed], np.eye(4), spec)
    row = m[int(spec.ego_v)]  # ego x = 0: the median crosses here
    assert row[int(round(spec.ego_u))] == MaskClass.MEDIAN
    assert (m[:, int(round(spec.ego_u)) + 35] == 0).all()  # y = -3.5: no paint there
    lane_col = m[:, int(round(spec.ego_u))]  # along x at y = 0
    xs = (spec.ego_v - np.flatnonzero(lane_col == MaskClass.LANE)) * spec.m_per_px
    assert len(xs) and np.all(((xs + 5.0) % 2.0) <= 1.0 + 1e-6)  # on-dashes only
    # moving the ego 2 m forward moves the paint 2 m backwards in ego (20 px down in the BEV)
    m2 = bev_mask([median], se2_to_T(2.0, 0.0, 0.0), spec)
    c1 = np.flatnonzero(m[int(spec.ego_v)] == MaskClass.MEDIAN)
    c2 = np.flatnonzero(m2[int(spec.ego_v) + 20] == MaskClass.MEDIAN)
    np.testing.assert_array_equal(c1, c2)


def test_painted_lines_carry_ids_types_and_are_clipped():
    spec = BevSpec()
    s = [PaintStroke(11, LandmarkType.PARKING, np.array([[-30.0, 2.0], [30.0, 2.0]]), role="longitudinal"),
         PaintStroke(12, LandmarkType.MEDIAN, np.array([[-30.0, 40.0], [30.0, 40.0]]), colour="yellow"),
         PaintStroke(13, LandmarkType.LANE, np.array([[-3.0, -1.0], [3.0, -1.0]]), dashed=True)]
    lines = by_id(painted_lines(s, np.eye(4), spec))
    assert set(lines) == {11, 13}
    np.testing.assert_allclose(lines[11].points_m, [[-9.0, 2.0], [9.0, 2.0]])
    assert lines[11].role == "longitudinal" and lines[13].dashed and lines[13].type == LandmarkType.LANE


def test_fill_convex_exact_handles_both_orientations():
    m1 = np.zeros((10, 10), np.uint8)
    m2 = np.zeros((10, 10), np.uint8)
    sq = np.array([[1.5, 1.5], [6.5, 1.5], [6.5, 4.5], [1.5, 4.5]])
    fill_convex_exact(m1, sq, 1)
    fill_convex_exact(m2, sq[::-1], 1)
    assert (m1 == m2).all() and m1.sum() == 5 * 3


@pytest.mark.parametrize("n", [0, 1])
def test_empty_inputs(n):
    assert bev_mask([], np.eye(4), BevSpec(10, 10, 0.1)).sum() == 0
    assert vehicle_boundary_lines([], X_RANGE) == []


def test_boundary_row_is_chosen_by_key_points_like_the_fitting():
    # a car whose body reaches into the BEV but whose key point (lane-facing edge middle) lies beyond
    # x_max + BOUNDARY_PAD_M is not part of the row (the fitting cannot see it either); nor is one beyond
    # the lateral limit (the BEV's half width, passed by the scene)
    from linemark.landmarks import BOUNDARY_PAD_M

    row = [car(1, -3.0, 4.0 + 2.3, np.pi / 2), car(2, 3.0, 4.2 + 2.3, np.pi / 2)]       # key points y 4.0, 4.2
    edge = car(3, X_RANGE[1] + BOUNDARY_PAD_M + 0.3, 3.5 + 2.3, np.pi / 2)               # key point y 3.5, out
    ln = vehicle_boundary_lines(row + [edge], X_RANGE)[0]
    np.testing.assert_allclose(ln.points_m[:, 1], 4.1)
    np.testing.assert_allclose(ln.points_m[:, 0], [-3.0 - BOUNDARY_PAD_M, 3.0 + BOUNDARY_PAD_M])
    inside = car(3, X_RANGE[1] + BOUNDARY_PAD_M - 0.3, 3.5 + 2.3, np.pi / 2)             # just inside: nearest
    ln = vehicle_boundary_lines(row + [inside], X_RANGE)[0]
    np.testing.assert_allclose(ln.points_m[:, 1], np.mean([4.0, 4.2, 3.5]))
    assert vehicle_boundary_lines(row, X_RANGE, max_lateral_m=3.9) == []

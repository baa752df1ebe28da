"""The parked cars' key points refined by their contact shadow in the BEV (linemark/fitting/contact.py)."""

import dataclasses

import cv2
import numpy as np
import pytest

from linemark.errors import ConfigError
from linemark.fitting.config import FittingConfig
from linemark.fitting.contact import refine_by_contact, row_lean_deg
from linemark.geometry.bev import BevSpec
from linemark.landmarks import MaskClass

SPEC = BevSpec()                     # 600 x 480 px at 0.03 m/px, the ego in the middle
M = SPEC.m_per_px
HALF_WIDTH = 0.95
CFG = FittingConfig(keypoint_std_m=(0.56, 0.56, 0.30, 0.30), contact_ratio=0.8, contact_angled_outward_m=0.2)


def u_of(y_m: float) -> float:
    return SPEC.ego_u - y_m / M


def floor_with_cars(edges_y_m, floor=120, shadow=0.5):
    """A BEV (H, W, 3) uint8 of an even floor with, per car, everything beyond its footprint edge ``y`` (away
    from the ego, over the whole image height) darkened to ``shadow`` times the floor; the class ids, all
    background."""
    lum = np.full(SPEC.shape, float(floor), np.float32)
    cols = np.arange(SPEC.width_px)
    for y in edges_y_m:
        beyond = cols < u_of(y) if y > 0 else cols > u_of(y)     # left (y > 0) is towards smaller u
        lum[:, beyond] = floor * shadow
    bev = np.repeat(np.rint(lum)[..., None], 3, axis=2).astype(np.uint8)
    return bev, np.zeros(SPEC.shape, np.uint8)


@pytest.mark.parametrize("true_y, key_y", [(2.4, 2.15), (2.4, 2.7), (-3.1, -2.8), (-3.1, -3.45)])
def test_a_car_moves_to_its_shadow_edge_from_either_side(true_y, key_y):
    bev, labels = floor_with_cars([true_y])
    cars = np.array([[1.0, key_y]])
    out, var, done = refine_by_contact(cars, np.array([0.3 ** 2]), bev, labels, SPEC, HALF_WIDTH, CFG)
    assert done.tolist() == [True]
    # the first dark pixel: within one pixel of the true edge (pixel centres are 0.03 m apart)
    assert out[0, 1] == pytest.approx(true_y, abs=1.5 * M)
    assert out[0, 0] == 1.0                                  # x is kept
    assert var[0] == pytest.approx(CFG.contact_std_m ** 2)   # the smaller of the two
    assert cars[0, 1] == key_y                               # the input is not modified


def test_an_edge_farther_than_the_limit_from_the_key_point_leaves_the_car_alone():
    # left: edge 0.25 m beyond its key point; right: 0.45 m. With a 0.3 m limit only the left car moves.
    bev, labels = floor_with_cars([2.4, -3.1])
    cars = np.array([[1.0, 2.15], [1.0, -2.65]])
    var0 = np.array([0.3 ** 2, 0.3 ** 2])
    out, var, done = refine_by_contact(cars, var0, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert done.tolist() == [True, True]                       # no limit: both move (the shipped default)
    gated = dataclasses.replace(CFG, contact_max_shift_m=0.3)
    out, var, done = refine_by_contact(cars, var0, bev, labels, SPEC, HALF_WIDTH, gated)
    assert done.tolist() == [True, False]
    assert out[0, 1] == pytest.approx(2.4, abs=1.5 * M) and out[1, 1] == -2.65
    assert var[0] == pytest.approx(CFG.contact_std_m ** 2) and var[1] == pytest.approx(0.3 ** 2)


def test_a_smaller_variance_is_kept_and_none_stays_none():
    bev, labels = floor_with_cars([2.4])
    cars = np.array([[0.0, 2.2]])
    _, var, _ = refine_by_contact(cars, np.array([0.05 ** 2]), bev, labels, SPEC, HALF_WIDTH, CFG)
    assert var[0] == pytest.approx(0.05 ** 2)
    out, var, done = refine_by_contact(cars, None, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert var is None and done.all() and out[0, 1] == pytest.approx(2.4, abs=1.5 * M)


def test_paint_in_front_of_the_car_is_neither_floor_nor_shadow():
    # a dark painted stripe 0.2 m in front of the edge: labelled, so it is not the edge
    bev, labels = floor_with_cars([2.4])
    stripe = slice(int(round(u_of(2.25))), int(round(u_of(2.15))) + 1)
    bev[:, stripe] = 30
    labels[:, stripe] = int(MaskClass.PARKING)
    out, _, done = refine_by_contact(np.array([[0.0, 2.1]]), None, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert done.all() and out[0, 1] == pytest.approx(2.4, abs=1.5 * M)
    # unlabelled, the same stripe is taken for the shadow (which is why the labels are read)
    out, _, _ = refine_by_contact(np.array([[0.0, 2.1]]), None, bev, np.zeros_like(labels), SPEC, HALF_WIDTH, CFG)
    assert out[0, 1] < 2.3


def test_no_shadow_in_reach_keeps_the_key_point():
    bev, labels = floor_with_cars([4.0])                     # the edge 1.5 m away: beyond the 0.6 m search
    cars = np.array([[0.0, 2.5], [0.0, -2.5]])
    var = np.array([0.09, 0.09])
    out, var_out, done = refine_by_contact(cars, var, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert not done.any() and np.array_equal(out, cars) and np.array_equal(var_out, var)


def test_a_faint_shadow_is_not_an_edge():
    bev, labels = floor_with_cars([2.4], shadow=0.9)        # darker by 10 %: above the 0.8 ratio
    _, _, done = refine_by_contact(np.array([[0.0, 2.2]]), None, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert not done.any()


def test_an_edge_on_too_few_rows_is_not_taken():
    bev, labels = floor_with_cars([2.4])
    v_car = int(round(SPEC.ego_v - 1.0 / M))
    rows = int(round(CFG.contact_rows_m / M))
    flat = np.full(3, 120, np.uint8)
    bev[v_car - rows: v_car + rows // 2] = flat              # the shadow on the last quarter of the car's rows only
    _, _, done = refine_by_contact(np.array([[1.0, 2.2]]), None, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert not done.any()
    _, _, done = refine_by_contact(np.array([[1.0, 2.2]]), None, bev, labels, SPEC, HALF_WIDTH,
                                   FittingConfig(keypoint_std_m=CFG.keypoint_std_m, contact_ratio=0.8, contact_min_rows=0.2))
    assert done.all()


def test_cars_ahead_outside_or_non_finite_are_left_alone():
    bev, labels = floor_with_cars([2.4, -2.4])
    cars = np.array([[3.0, 0.5],          # ahead of the ego, within its width
                     [0.0, 7.0],          # its search window leaves the BEV (7.2 m half width)
                     [9.2, 2.2],          # most of its rows are beyond the BEV (x <= 8.99 m)
                     [np.nan, 2.2],
                     [0.0, np.inf],
                     [0.0, -2.2]])        # the only one refined
    out, _, done = refine_by_contact(cars, None, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert done.tolist() == [False, False, False, False, False, True]
    assert np.array_equal(out[:5], cars[:5], equal_nan=True)
    assert out[5, 1] == pytest.approx(-2.4, abs=1.5 * M)


def test_off_or_empty_does_nothing_and_shapes_are_checked():
    bev, labels = floor_with_cars([2.4])
    cars = np.array([[0.0, 2.2]])
    off = FittingConfig(keypoint_std_m=CFG.keypoint_std_m, contact_ratio=0.0)
    out, _, done = refine_by_contact(cars, None, bev, labels, SPEC, HALF_WIDTH, off)
    assert not done.any() and np.array_equal(out, cars)
    out, var, done = refine_by_contact(np.zeros((0, 2)), np.zeros(0), bev, labels, SPEC, HALF_WIDTH, CFG)
    assert out.shape == (0, 2) and len(var) == 0 and len(done) == 0
    with pytest.raises(ValueError, match="do not match the BEV spec"):
        refine_by_contact(cars, None, bev[:100], labels, SPEC, HALF_WIDTH, CFG)


@pytest.mark.parametrize("field, value", [("contact_ratio", 1.0), ("contact_ratio", -0.1), ("contact_min_rows", 0.0),
                                          ("contact_ground_m", 0.6), ("contact_std_m", 0.0), ("contact_rows_m", -1.0),
                                          ("contact_angled_lean_deg", 0.0), ("contact_angled_lean_deg", 90.0),
                                          ("contact_angled_outward_m", -0.1), ("contact_angled_outward_m", 0.7), ("contact_max_shift_m", 0.0)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        FittingConfig(**{field: value})


def test_a_slanted_edge_gives_its_position_at_the_cars_middle_row():
    # an angled car: the footprint edge runs at 30 deg to x; the median over the rows is the edge at the key
    # point's x (its facing edge's mid-point), whatever the slant
    lum = np.full(SPEC.shape, 120.0, np.float32)
    x_of_row = (SPEC.ego_v - np.arange(SPEC.height_px)) * M
    x_key = 1.0
    for v, x in enumerate(x_of_row):
        y_edge = 2.5 + np.tan(np.radians(30)) * (x - x_key)
        lum[v, np.arange(SPEC.width_px) < u_of(y_edge)] = 40.0
    bev = np.repeat(lum[..., None], 3, axis=2).astype(np.uint8)
    out, _, done = refine_by_contact(np.array([[x_key, 2.3]]), None, bev, np.zeros(SPEC.shape, np.uint8), SPEC,
                                     HALF_WIDTH, CFG)
    assert done.all() and out[0, 1] == pytest.approx(2.5, abs=1.5 * M)


def test_on_by_default_at_the_measured_ratio():
    assert FittingConfig().contact_ratio == pytest.approx(0.82)


def test_only_the_cars_the_boundary_rule_could_pick_are_read():
    from linemark.fitting.contact import boundary_candidates

    cars = np.array([[0.0, 2.0],      # the left side's nearest
                     [3.0, 5.7],      # 3.7 m further out: within the 3.8 m a row can reach
                     [-2.0, 6.5],     # the row behind (4.5 m further): never in this frame's row
                     [1.0, -3.0],     # the right side's nearest
                     [0.0, 0.5],      # ahead, within the ego's width
                     [12.0, 2.5],     # beyond the BEV's x range and the line's padding
                     [np.nan, 2.5]])
    assert boundary_candidates(cars, SPEC, HALF_WIDTH, CFG) == [0, 1, 3]
    # the far car keeps its key point even with a shadow edge in reach
    bev, labels = floor_with_cars([2.2, 6.7])
    out, _, done = refine_by_contact(cars[[0, 2]], None, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert done.tolist() == [True, False] and out[1, 1] == 6.5


def px_of(x_m: float, y_m: float) -> tuple[int, int]:
    return int(round(u_of(y_m))), int(round(SPEC.ego_v - x_m / M))


def slot_row(labels: np.ndarray, side: int, lean_deg: float, aisle_deg: float = 0.0, entrance_m: float = 2.0,
             depth_m: float = 5.0, width_m: float = 2.6) -> np.ndarray:
    """Paint (parking class, 0.15 m wide) a row of slots on ``side`` (+1 left): its entrance line at ``|y|`` =
    ``entrance_m`` and dividers every ``width_m`` leaning ``lean_deg`` from the entrance line's normal; the row turned
    by ``aisle_deg`` about the ego (an ego not aligned with its aisle)."""
    a, lean = np.radians(aisle_deg), np.radians(lean_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    thick = int(round(0.15 / M))

    def seg(p, q):
        (x0, y0), (x1, y1) = rot @ np.asarray(p, float), rot @ np.asarray(q, float)
        cv2.line(labels, px_of(x0, y0), px_of(x1, y1), int(MaskClass.PARKING), thick)

    y0, y1 = side * entrance_m, side * (entrance_m + depth_m)
    seg((-12.0, y0), (12.0, y0))
    for x in np.arange(-12.0, 12.0, width_m):
        seg((x, y0), (x + depth_m * np.tan(lean), y1))
    return labels


@pytest.mark.parametrize("aisle_deg", [0.0, 12.0])
def test_the_lean_tells_angled_rows_from_perpendicular_ones(aisle_deg):
    labels = np.zeros(SPEC.shape, np.uint8)
    slot_row(labels, +1, 0.0, aisle_deg)                 # left: perpendicular slots
    slot_row(labels, -1, 30.0, aisle_deg)                # right: slots leaning 30 deg
    lean = row_lean_deg(labels, SPEC, HALF_WIDTH)
    assert lean[1.0] < 3.0
    assert 20.0 < lean[-1.0] < 35.0
    # a side without dividers has no lean; only the sides asked for are measured
    labels[:, : int(SPEC.ego_u)] = 0
    lean = row_lean_deg(labels, SPEC, HALF_WIDTH)
    assert np.isnan(lean[1.0]) and lean[-1.0] > 20.0
    assert list(row_lean_deg(labels, SPEC, HALF_WIDTH, sides={-1.0})) == [-1.0]


@pytest.mark.parametrize("aisle_deg", [25.0, -25.0, 40.0])
def test_the_lean_is_read_across_the_aisle_the_fitted_lines_give(aisle_deg):
    # an ego turned against its aisle: each side is the band along the aisle, and the split starts from its normal
    for lean_left, lean_right in ((0.0, 30.0), (30.0, 0.0)):
        labels = np.zeros(SPEC.shape, np.uint8)
        slot_row(labels, +1, lean_left, aisle_deg)
        slot_row(labels, -1, lean_right, aisle_deg)
        lean = row_lean_deg(labels, SPEC, HALF_WIDTH, aisle_heading_rad=np.radians(aisle_deg))
        perpendicular, angled = (1.0, -1.0) if lean_left == 0.0 else (-1.0, 1.0)
        assert lean[perpendicular] < 1.0
        assert 25.0 < lean[angled] < 36.0
    # read against the ego heading instead, the far ends of the rows cross into the other side's band
    # (40 deg: the perpendicular row reads 5-7 deg)
    if aisle_deg == 40.0:
        assert row_lean_deg(labels, SPEC, HALF_WIDTH)[-1.0] > 3.0


def test_a_car_in_an_angled_row_is_put_further_out_by_the_calibration():
    bev, _ = floor_with_cars([2.6, -2.6])
    labels = np.zeros(SPEC.shape, np.uint8)
    slot_row(labels, +1, 30.0, entrance_m=1.7)           # the left row is angled, the right one perpendicular
    slot_row(labels, -1, 0.0, entrance_m=1.7)
    cars = np.array([[-0.5, 2.45], [-0.5, -2.45]])      # (their floor clear of the entrance lines)
    out, _, done = refine_by_contact(cars, None, bev, labels, SPEC, HALF_WIDTH, CFG)
    assert done.all()
    assert out[0, 1] == pytest.approx(2.6 + CFG.contact_angled_outward_m, abs=1.5 * M)
    assert out[1, 1] == pytest.approx(-2.6, abs=1.5 * M)
    plain = FittingConfig(keypoint_std_m=CFG.keypoint_std_m, contact_ratio=0.8, contact_angled_outward_m=0.0)
    out, _, _ = refine_by_contact(cars, None, bev, labels, SPEC, HALF_WIDTH, plain)
    assert out[0, 1] == pytest.approx(2.6, abs=1.5 * M)


def test_the_refiners_cars_are_not_moved_by_an_edge_unless_asked():
    # both cars 0.25 m inward of their shadow edge; the left one's key point is the refiner's
    bev, labels = floor_with_cars([2.4, -3.1])
    cars = np.array([[1.0, 2.15], [1.0, -2.85]])
    var0 = np.array([0.1 ** 2, 0.3 ** 2])
    fixed = np.array([True, False])
    out, var, done = refine_by_contact(cars, var0, bev, labels, SPEC, HALF_WIDTH, CFG, fixed=fixed)
    assert done.tolist() == [False, True]
    assert out[0].tolist() == cars[0].tolist() and var[0] == var0[0]       # kept, with its own variance
    assert out[1, 1] == pytest.approx(-3.1, abs=1.5 * M)
    # contact_refined: the step moves every car, as before session 36
    both = dataclasses.replace(CFG, contact_refined=True)
    out, _, done = refine_by_contact(cars, var0, bev, labels, SPEC, HALF_WIDTH, both, fixed=fixed)
    assert done.all() and out[0, 1] == pytest.approx(2.4, abs=1.5 * M)
    # every candidate fixed: nothing is read or moved
    out, var, done = refine_by_contact(cars, var0, bev, labels, SPEC, HALF_WIDTH, CFG, fixed=np.array([True, True]))
    assert not done.any() and out.tolist() == cars.tolist() and var.tolist() == var0.tolist()


def test_the_refiners_cars_in_an_angled_row_are_put_out_by_their_own_calibration():
    bev, _ = floor_with_cars([2.6, -2.6])
    labels = np.zeros(SPEC.shape, np.uint8)
    slot_row(labels, +1, 30.0, entrance_m=1.7)           # the left row is angled, the right one perpendicular
    slot_row(labels, -1, 0.0, entrance_m=1.7)
    cars = np.array([[-0.5, 2.45], [-0.5, -2.45]])
    var0 = np.array([0.05 ** 2, 0.05 ** 2])
    cfg = dataclasses.replace(CFG, contact_refined_outward_m=0.07)
    out, var, done = refine_by_contact(cars, var0, bev, labels, SPEC, HALF_WIDTH, cfg, fixed=np.array([True, True]))
    assert done.tolist() == [True, False]
    assert out[0, 1] == pytest.approx(2.45 + 0.07)               # the key point itself, not the edge, moved out
    assert out[1, 1] == -2.45
    assert var.tolist() == var0.tolist()
    with pytest.raises(ConfigError, match="contact_refined_outward_m"):
        dataclasses.replace(CFG, contact_refined_outward_m=-0.1)


def test_the_step_runs_while_it_can_move_a_car():
    from linemark.fitting.contact import moves_any

    all_fixed, some = np.array([True, True]), np.array([True, False])
    assert moves_any(CFG, None) and moves_any(CFG, some)
    assert not moves_any(CFG, all_fixed)                                        # the refiner's cars only, no shift
    assert moves_any(dataclasses.replace(CFG, contact_refined_outward_m=0.03), all_fixed)   # their angled-row shift
    assert moves_any(dataclasses.replace(CFG, contact_refined=True), all_fixed)
    assert not moves_any(dataclasses.replace(CFG, contact_ratio=0.0), some)

"""One frame's fitting (linemark/fitting/fit.py)."""

import numpy as np
import pytest
from _fitting_masks import labels_from

from linemark.fitting import FittingConfig, fit_frame
from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType
from linemark.structures import BevMasks, VehicleBoxes

SPEC = BevSpec()


def test_all_painted_types():
    lab = labels_from(SPEC.shape, c2=[((140, 0), (140, 599))], c3=[((330, 0), (330, 599))],
                      c1=[((40, 0), (40, 599))] + [((0, v), (40, v)) for v in range(10, 600, 83)])
    det = fit_frame(BevMasks.from_labels(lab), VehicleBoxes.empty(), None, SPEC)
    assert sorted(det.type.tolist()) == [1, 2, 3]
    lane = det.of_type(LandmarkType.LANE)
    assert lane.lateral_m[0] == pytest.approx((SPEC.ego_u - 140) * SPEC.m_per_px, abs=0.01)
    assert np.all(np.isnan(det.sigma)) and np.all(det.accepted)


def test_short_lines_dropped():
    lab = labels_from(SPEC.shape, c2=[((140, 300), (140, 320))])
    assert len(fit_frame(BevMasks.from_labels(lab), VehicleBoxes.empty(), None, SPEC)) == 0


def test_empty_mask_and_wrong_shape():
    empty = BevMasks.from_labels(np.zeros(SPEC.shape, np.uint8))
    assert len(fit_frame(empty, VehicleBoxes.empty(), None, SPEC)) == 0
    with pytest.raises(ValueError):
        fit_frame(BevMasks.from_labels(np.zeros((10, 10), np.uint8)), VehicleBoxes.empty(), None, SPEC)


def test_nan_boxes_do_not_crash():
    from linemark.geometry.synthetic_rig import synthetic_rig
    vb = VehicleBoxes(np.array([[np.nan, 0, 10, 10]]), [1.0], [2])
    det = fit_frame(BevMasks.from_labels(np.zeros(SPEC.shape, np.uint8)), vb, synthetic_rig((640, 480)), SPEC)
    assert len(det) == 0


def test_config_validation():
    from linemark.errors import ConfigError
    with pytest.raises(ConfigError, match="method"):
        FittingConfig(method="hough")
    with pytest.raises(ConfigError, match="scan_interval_px"):
        FittingConfig(scan_interval_px=0)
    with pytest.raises(ConfigError, match="field 'aisle_cluster_deg' must lie in"):
        FittingConfig(aisle_cluster_deg=-1.0)
    # method 'paper' is Algorithm 1's mean angle of all lines
    assert FittingConfig(method="paper").aisle_clusters_deg == 0.0 and FittingConfig().aisle_clusters_deg == 20.0
    with pytest.raises(ConfigError, match="field 'aisle_prior_memory' must lie in"):
        FittingConfig(aisle_prior_memory=1.0)
    with pytest.raises(ConfigError, match="'parking_extend_gap_m'"):
        FittingConfig(parking_extend_gap_m=0.0)


def test_parking_follows_aisle_prior_without_lane_lines():
    # ego in a cross aisle: the longitudinal parking lines run across the heading (rows), the dividers along it
    segs = [((0, 150), (479, 150))] + [((u, 150), (u, 0)) for u in range(20, 480, 83)]
    lab = labels_from(SPEC.shape, c1=segs)
    m = BevMasks.from_labels(lab)
    along = fit_frame(m, VehicleBoxes.empty(), None, SPEC)                        # prior: the ego heading
    across = fit_frame(m, VehicleBoxes.empty(), None, SPEC, aisle_heading_rad=np.pi / 2)
    assert np.all(np.abs(np.abs(across.heading_rad) - np.pi / 2) < np.deg2rad(1)) and len(across) == 1
    assert not np.any(np.abs(np.abs(along.heading_rad) - np.pi / 2) < np.deg2rad(1))


def test_aisle_heading_of():
    from linemark.fitting.fit import aisle_heading_of
    lab = labels_from(SPEC.shape, c2=[((140, 0), (200, 599))])
    det = fit_frame(BevMasks.from_labels(lab), VehicleBoxes.empty(), None, SPEC)
    assert aisle_heading_of(det) == pytest.approx(det.heading_rad[0])
    assert aisle_heading_of(det[det.type == 1]) is None


def test_the_painted_lines_can_be_fitted_first_and_their_aisle_angle_read():
    # (the pipeline fits them before the contact refinement, which reads the rows' lean against that angle)
    from linemark.fitting.fit import fit_painted, painted_aisle_heading

    lab = labels_from(SPEC.shape, c3=[((200, 0), (260, 599))],
                      c1=[((40, 0), (40, 599))] + [((0, v), (40, v)) for v in range(10, 600, 83)])
    m = BevMasks.from_labels(lab)
    painted = fit_painted(lab, FittingConfig(), SPEC.m_per_px)
    once = fit_frame(m, VehicleBoxes.empty(), None, SPEC, painted=painted)
    again = fit_frame(m, VehicleBoxes.empty(), None, SPEC)
    assert np.array_equal(once.extent_m, again.extent_m) and np.array_equal(once.type, again.type)
    median = once.of_type(LandmarkType.MEDIAN)
    assert painted_aisle_heading(painted) == pytest.approx(float(median.heading_rad[0]) % np.pi - np.pi * (
        float(median.heading_rad[0]) % np.pi > np.pi / 2), abs=1e-6)
    # without lane or median lines: the prior, else the ego heading
    only_parking = [ln for ln in painted if ln.type == LandmarkType.PARKING]
    assert painted_aisle_heading(only_parking, 0.3) == 0.3 and painted_aisle_heading(only_parking) == 0.0


def test_aisle_angle_clusters_and_the_prior_picks_one():
    from linemark.fitting.fit import aisle_angle
    # two lines across the heading and a longer one 62 deg off them: the mean of all is neither
    w, h = [2.4, 1.0, 5.2], [np.deg2rad(-88.0), np.deg2rad(-90.0), np.deg2rad(-26.0)]
    assert aisle_angle(w, h, np.deg2rad(90.0)) == pytest.approx(np.deg2rad(-88.6), abs=np.deg2rad(0.1))
    assert aisle_angle(w, h) == pytest.approx(np.deg2rad(-26.0))           # no prior: the heaviest cluster
    assert aisle_angle(w, h, 0.3) == pytest.approx(np.deg2rad(-26.0))      # the cluster nearest the prior
    mixed = aisle_angle(w, h, np.deg2rad(90.0), cluster_deg=0.0)
    assert np.deg2rad(-60.0) < mixed < np.deg2rad(-35.0)
    # lines that agree: their weighted mean whatever the prior
    assert aisle_angle([1.0, 1.0], [0.1, -0.1], 1.4) == pytest.approx(0.0, abs=1e-12)
    assert aisle_angle([], []) is None


def test_parking_at_a_lots_end_follows_the_aisle_seen_before():
    # the ego drives along the lot's end aisle: a row's end (its entrance line across the heading, with the two
    # dividers of its first slot along it), a median across, and a false median along an angled divider, longer
    segs = [((0, 300), (100, 300)), ((4, 300), (4, 140)), ((96, 300), (96, 140)), ((0, 140), (100, 140))]
    lab = labels_from(SPEC.shape, c1=segs, c3=[((0, 450), (90, 450)), ((130, 200), (260, 460))])
    m = BevMasks.from_labels(lab)
    across = np.pi / 2
    found = fit_frame(m, VehicleBoxes.empty(), None, SPEC, aisle_heading_rad=across)
    park = found.of_type(LandmarkType.PARKING)
    assert len(park) == 2 and np.all(np.abs(np.abs(park.heading_rad) - np.pi / 2) < np.deg2rad(1))
    # the mean of all lines (and the false median kept): the traversal runs at neither angle and finds none
    plain = FittingConfig(aisle_cluster_deg=0.0, grid_tolerance_deg=0.0)
    lost = fit_frame(m, VehicleBoxes.empty(), None, SPEC, plain, aisle_heading_rad=across)
    assert len(lost.of_type(LandmarkType.PARKING)) == 0
    # each of the two alone finds them: the cluster nearest the prior, or the false median dropped off the grid
    for cfg in (FittingConfig(grid_tolerance_deg=0.0), FittingConfig(aisle_cluster_deg=0.0)):
        assert len(fit_frame(m, VehicleBoxes.empty(), None, SPEC, cfg, aisle_heading_rad=across).of_type(LandmarkType.PARKING)) == 2


def test_lane_and_median_lines_off_the_aisle_grid_are_dropped_with_a_prior():
    # a median along the ego's aisle (heading 0), one across it (a cross aisle's) and a false one 35 deg off both
    lab = labels_from(SPEC.shape, c3=[((240, 0), (240, 250)), ((0, 500), (150, 500)), ((300, 300), (440, 100))])
    m = BevMasks.from_labels(lab)
    grid = FittingConfig()                                          # (grid_tolerance_deg 15)
    assert grid.grid_tolerance_deg == 15.0

    def median_headings(cfg, prior):
        det = fit_frame(m, VehicleBoxes.empty(), None, SPEC, cfg, aisle_heading_rad=prior)
        return sorted(round(float(np.degrees(h)) % 180) for h in det.of_type(LandmarkType.MEDIAN).heading_rad)

    assert len(median_headings(grid, 0.0)) == 2 and 0 in median_headings(grid, 0.0)
    assert 90 in median_headings(grid, 0.0)
    assert len(median_headings(grid, None)) == 3                  # no prior: nothing to hold them against
    assert len(median_headings(FittingConfig(grid_tolerance_deg=0.0), 0.0)) == 3        # 0: off
    with pytest.raises(Exception, match="grid_tolerance_deg"):
        FittingConfig(grid_tolerance_deg=50.0)


def test_one_painted_stroke_keeps_one_class():
    # a slot-entrance line along the aisle (parking, 18 m) with a 2.7 m stretch of it painted median, and a real
    # median 2.4 m beside it (80 px away): the stretch is dropped, the real median is not
    lab = labels_from(SPEC.shape, c1=[((100, 0), (100, 599))], c3=[((100, 250), (100, 340)), ((180, 250), (180, 330))])
    m = BevMasks.from_labels(lab)

    def fitted(cfg):
        det = fit_frame(m, VehicleBoxes.empty(), None, SPEC, cfg, aisle_heading_rad=0.0)
        return {LandmarkType(int(t)).slug: sorted(round(float(u)) for u in det.intercept_px[det.type == t])
                for t in np.unique(det.type)}

    got = fitted(FittingConfig())
    assert got["parking"] == [100] and got["median"] == [180]
    both = fitted(FittingConfig(stroke_tolerance_px=0.0))
    assert both["parking"] == [100] and both["median"] == [100, 180]


def test_one_class_per_stroke_keeps_the_longer_line():
    from linemark.fitting.fit import one_class_per_stroke
    from linemark.fitting.lines import FittedLine

    def line(kind, u, v0, v1):
        return FittedLine(kind, np.array([float(u), float(v1)]), np.array([0.0, -1.0]), 0.0, float(v1 - v0))

    park, med = LandmarkType.PARKING, LandmarkType.MEDIAN
    # a median along a longer parking line is dropped; a parking line along a longer median is dropped
    a, p = one_class_per_stroke([line(med, 100, 250, 340)], [line(park, 101, 0, 599)], 4.0)
    assert a == [] and len(p) == 1
    a, p = one_class_per_stroke([line(med, 100, 0, 599)], [line(park, 99, 250, 340)], 4.0)
    assert len(a) == 1 and p == []
    # parallel lines 10 px apart, and collinear lines end to end, are two strokes: both kept
    for med_line, park_line in ((line(med, 110, 0, 599), line(park, 100, 250, 340)),
                                (line(med, 100, 0, 240), line(park, 100, 260, 599))):
        a, p = one_class_per_stroke([med_line], [park_line], 4.0)
        assert len(a) == 1 and len(p) == 1
    from linemark.errors import ConfigError
    with pytest.raises(ConfigError, match="'stroke_tolerance_px'"):
        FittingConfig(stroke_tolerance_px=-1.0)


def test_a_double_line_whose_strokes_touch_gives_two_lines():
    # a double median (strokes 9 px apart) whose paint merges over 9 m of it: the scan lines there meet one wide
    # run, which both fitted lines cross; unexplained, its centre gave a third line between them
    lab = labels_from(SPEC.shape, c3=[((100, 0), (100, 599)), ((109, 0), (109, 599))])
    lab[150:450, 98:112] = 3
    det = fit_frame(BevMasks.from_labels(lab), VehicleBoxes.empty(), None, SPEC)
    med = det.of_type(LandmarkType.MEDIAN)
    assert sorted(np.round(med.intercept_px, 1).tolist()) == [100.0, 109.0]

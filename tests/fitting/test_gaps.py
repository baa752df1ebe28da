"""Solid lines cut where their paint stops (linemark/fitting/gaps.py, through fit_frame)."""

import numpy as np
import pytest
from _fitting_masks import labels_from

from linemark.fitting import FittingConfig, fit_frame
from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType
from linemark.structures import BevMasks, VehicleBoxes

SPEC = BevSpec()          # 0.03 m/px: 3 m = 100 px
M = SPEC.m_per_px


def _fit(cfg=None, **segments):
    return fit_frame(BevMasks.from_labels(labels_from(SPEC.shape, **segments)), VehicleBoxes.empty(), None, SPEC,
                     cfg or FittingConfig())


def _v_range(det, k):
    """(v_min, v_max) BEV rows of detection k's visible extent."""
    v = SPEC.ego_v - det.extent_m[k, :, 0] / M
    return sorted(v.tolist())


@pytest.mark.parametrize("cls", ["c1", "c3"])
def test_a_row_with_a_gap_gives_one_line_per_piece(cls):
    # two collinear pieces, rows 0-150 and 380-599 (a 230 px = 6.9 m gap): as one line its extent would span
    # the empty stretch; cut, each piece is its own line along its own paint
    det = _fit(**{cls: [((200, 0), (200, 150)), ((200, 380), (200, 599))]})
    assert len(det) == 2
    spans = sorted(_v_range(det, k) for k in range(2))
    assert spans[0] == pytest.approx([0, 150], abs=4) and spans[1] == pytest.approx([380, 599], abs=4)
    assert det.lateral_m == pytest.approx([(SPEC.ego_u - 200) * M] * 2, abs=0.01)
    # the same without splitting: one line over the gap
    assert len(_fit(FittingConfig(split_gap_m=0), **{cls: [((200, 0), (200, 150)), ((200, 380), (200, 599))]})) == 1


def test_a_gap_narrower_than_a_car_does_not_split():
    # 60 px = 1.8 m (paint hidden by a parked car): one line
    det = _fit(c1=[((200, 0), (200, 270)), ((200, 330), (200, 599))])
    assert len(det) == 1 and _v_range(det, 0) == pytest.approx([0, 599], abs=4)


def test_dashed_lane_lines_are_never_split():
    dashes = [((140, v), (140, v + 60)) for v in range(0, 600, 180)]      # 1.8 m dashes, 3.6 m gaps
    det = _fit(c2=dashes)
    assert len(det) == 1 and det.type[0] == int(LandmarkType.LANE)


def test_far_apart_blobs_are_not_bridged():
    # two straight median blobs 10 m apart along the aisle and 6 px (0.18 m) apart across it: the group's fit is
    # one line through both, slanted by their offset and spanning the empty 10 m; cut and refitted, each blob
    # is its own line along its own paint
    blobs = [((100, 20), (100, 140)), ((106, 460), (106, 580))]
    one = _fit(FittingConfig(split_gap_m=0), c3=blobs)
    assert len(one) == 1 and abs(np.degrees(one.heading_rad[0])) > 0.5
    det = _fit(c3=blobs)
    assert len(det) == 2
    assert np.degrees(np.abs(det.heading_rad)).tolist() == pytest.approx([0, 0], abs=0.1)
    assert sorted(det.lateral_m.tolist()) == pytest.approx(sorted((SPEC.ego_u - u) * M for u in (100, 106)), abs=0.01)


def test_solid_fragments_under_two_metres_are_dropped_dashes_kept():
    # 50 px = 1.5 m pieces: a median fragment is dropped, a lane dash kept
    assert len(_fit(c3=[((300, 200), (300, 250))])) == 0
    assert len(_fit(c2=[((300, 200), (300, 250))])) == 1
    assert len(_fit(FittingConfig(min_solid_length_m=1.0), c3=[((300, 200), (300, 250))])) == 1


def test_split_gap_is_validated():
    with pytest.raises(Exception, match="split_gap_m"):
        FittingConfig(split_gap_m=-1)


def test_double_stretch_then_single_gives_no_duplicate_piece():
    # a median doubled at the bottom (two lines 9 px apart), single at the top, with a 6 m gap between: Algorithm 1
    # fits two lines over the double stretch which both run on over the single one; cut, the single stretch
    # must come out once
    det = _fit(c3=[((180, 420), (180, 599)), ((189, 420), (189, 599)), ((184, 0), (184, 115))])
    tops = [k for k in range(len(det)) if _v_range(det, k)[1] < 200]
    assert len(det) == 3 and len(tops) == 1


def test_paper_method_is_algorithm_1_without_cuts():
    row = [((200, 0), (200, 150)), ((200, 380), (200, 599))]
    assert len(_fit(FittingConfig(method="paper"), c3=row)) == 1
    assert len(_fit(FittingConfig(method="paper"), c3=[((300, 200), (300, 250))])) == 1   # 1.5 m: kept (1 m minimum)


def test_a_ragged_parking_line_keeps_the_extent_of_its_paint():
    # an entrance line across the heading, 3 m, whose paint is broken by 3 px gaps except in a 1.4 m middle
    # (a network's ragged paint far off in the BEV): the traversal keeps runs of 1.2 m only there, shorter than
    # min_solid_length_m, so without growing its extent over the paint beside it the line is dropped
    segs = [((100, 300), (108, 300)), ((118, 300), (126, 300)), ((136, 300), (176, 300)), ((186, 300), (194, 300))]
    m = BevMasks.from_labels(labels_from(SPEC.shape, c1=segs))
    grown = fit_frame(m, VehicleBoxes.empty(), None, SPEC, aisle_heading_rad=np.pi / 2)
    assert len(grown) == 1
    ends = np.sort(SPEC.ego_to_bev_px(grown.extent_m[0])[:, 0])
    assert ends[0] == pytest.approx(97, abs=1) and ends[1] == pytest.approx(197, abs=1)
    assert abs(abs(grown.heading_rad[0]) - np.pi / 2) < np.deg2rad(1)
    off = FittingConfig(parking_extend_m=0.0)
    assert len(fit_frame(m, VehicleBoxes.empty(), None, SPEC, off, aisle_heading_rad=np.pi / 2)) == 0
    # paint beyond a gap wider than parking_extend_gap_m (0.3 m) does not count: the middle alone is a fragment
    apart = labels_from(SPEC.shape, c1=[((100, 300), (108, 300)), ((136, 300), (176, 300))])
    assert len(fit_frame(BevMasks.from_labels(apart), VehicleBoxes.empty(), None, SPEC, aisle_heading_rad=np.pi / 2)) == 0


def test_extend_to_paint_grows_only_the_extent():
    from linemark.fitting.gaps import extend_to_paint
    from linemark.fitting.lines import FittedLine
    lab = labels_from(SPEC.shape, c1=[((100, 300), (200, 300))])
    ln = FittedLine(LandmarkType.PARKING, np.array([150.0, 300.0]), np.array([1.0, 0.0]), -20.0, 20.0, 99)
    out = extend_to_paint(ln, lab, 4.0, 80.0, 10.0)
    assert out.t0 == pytest.approx(-50 - 2, abs=1) and out.t1 == pytest.approx(50 + 2, abs=1)
    assert np.array_equal(out.point_px, ln.point_px) and out.n_points == 99
    # no paint beside it: unchanged; a reach shorter than the paint stops at the reach
    assert extend_to_paint(ln, np.zeros_like(lab), 4.0, 80.0, 10.0) is ln
    assert extend_to_paint(ln, lab, 4.0, 10.0, 10.0).t1 == pytest.approx(20.0 + 10.0 + 4.0, abs=0.5)   # (+ the band)


def test_a_short_parking_line_on_a_median_line_is_not_grown():
    # the network painted a stretch of a median line as parking: one of the two classes is false there, and the
    # parking fragment stays too short to keep (as without growing), while the same paint alone is grown
    park = [((240, 300), (240, 308)), ((240, 318), (240, 326)), ((240, 336), (240, 376)), ((240, 386), (240, 394))]
    on_median = labels_from(SPEC.shape, c3=[((240, 0), (240, 599))])
    on_median[labels_from(SPEC.shape, c1=park) == 1] = 1
    det = fit_frame(BevMasks.from_labels(on_median), VehicleBoxes.empty(), None, SPEC, aisle_heading_rad=0.0)
    assert int(LandmarkType.PARKING) not in det.type.tolist() and int(LandmarkType.MEDIAN) in det.type.tolist()
    alone = fit_frame(BevMasks.from_labels(labels_from(SPEC.shape, c1=park)), VehicleBoxes.empty(), None, SPEC,
                      aisle_heading_rad=0.0)
    assert alone.type.tolist() == [int(LandmarkType.PARKING)]

"""The failure tally of the painted lines (linemark/eval/diagnosis.py) on hand-made frames."""

import numpy as np
from test_matching import SPEC, det, seg

from linemark.eval.diagnosis import FailureTally, format_tally, segment_coverage, tally_frame
from linemark.eval.matching import MatchRule, match_frame
from linemark.landmarks import LandmarkType, MaskClass

RULE = MatchRule()
PARKING, MEDIAN = int(LandmarkType.PARKING), int(LandmarkType.MEDIAN)


def _paint(labels, a, b, cls):
    """Paint the ego-metre segment a-b into the class mask (3 px wide)."""
    import cv2

    pa, pb = np.rint(SPEC.ego_to_bev_px(np.array([a, b], float))).astype(int)
    cv2.line(labels, tuple(map(int, pa)), tuple(map(int, pb)), int(cls), 3)


def test_coverage_counts_the_painted_part_of_a_segment():
    labels = np.zeros(SPEC.shape, np.uint8)
    g = [seg(PARKING, (-4, 2.0), (4, 2.0)), seg(int(LandmarkType.VEHICLE_BOUNDARY), (-4, -3.0), (4, -3.0))]
    _paint(labels, (-4, 2.0), (0, 2.0), MaskClass.PARKING)         # the first half only
    cov = segment_coverage(labels, g, SPEC, RULE)
    assert 0.45 < cov[0] < 0.56 and np.isnan(cov[1])                 # boundary lines have no mask class
    _paint(labels, (-4, 2.0), (4, 2.0), MaskClass.MEDIAN)             # another class does not count
    assert segment_coverage(labels, g, SPEC, RULE)[0] < 0.1


def test_missed_lines_by_coverage_nearest_detection_and_side():
    labels = np.zeros(SPEC.shape, np.uint8)
    gts = [seg(PARKING, (-4, 2.0), (4, 2.0), gid=1),      # painted, no detection: the fitting lost it
           seg(PARKING, (-4, -6.0), (4, -6.0), gid=2),    # not painted, 6 m to the side
           seg(PARKING, (-4, 4.0), (4, 4.0), gid=3),      # found
           seg(PARKING, (-4, -2.0), (4, -2.0), gid=4)]    # a detection 0.25 m off: a near miss
    _paint(labels, (-4, 2.0), (4, 2.0), MaskClass.PARKING)
    dets = det([(PARKING, (-4, 4.0), (4, 4.0)), (PARKING, (-4, -2.25), (4, -2.25))])
    m = match_frame(dets, gts, RULE)
    assert m.gt_det.tolist()[:3] == [-1, -1, 0]
    t = FailureTally()
    tally_frame(t, segment_coverage(labels, gts, SPEC, RULE), dets, m, RULE)
    missed = t.missed["parking"]
    assert missed == {"painted, nearest detection none": 1, "not painted, nearest detection none": 1,
                      "not painted, nearest detection near": 1}
    assert t.lateral["parking"] == {"|y| < 3 m, missed": 2, "3-5 m, found": 1, ">= 5 m, missed": 1}
    assert t.false["parking"] == {"near miss": 1}             # the 0.25 m one is also a false detection
    text = "\n".join(format_tally(t.to_json()))
    assert "missed 3" in text and "3-5 m 1 / 0" in text and ">= 5 m 0 / 1" in text


def test_false_detections_other_type_duplicate_and_nothing():
    gts = [seg(MEDIAN, (-4, 1.0), (4, 1.0), gid=1), seg(PARKING, (-4, 3.0), (4, 3.0), gid=2)]
    dets = det([(MEDIAN, (-4, 1.0), (4, 1.0)),       # matched
                (MEDIAN, (-4, 1.05), (4, 1.05)),     # a second one on the same line: duplicate
                (MEDIAN, (-4, 3.0), (4, 3.0)),       # on the parking line: other type
                (MEDIAN, (-4, -5.0), (4, -5.0))])    # nothing there
    m = match_frame(dets, gts, RULE)
    t = FailureTally()
    tally_frame(t, None, dets, m, RULE)
    assert t.false["median"] == {"duplicate": 1, "other type": 1, "nothing there": 1}
    assert t.missed["parking"] == {"coverage unknown, nearest detection none": 1}


def test_tallies_merge_by_adding():
    a, b = FailureTally(), FailureTally()
    a.false["lane"]["nothing there"] = 2
    b.false["lane"]["nothing there"] = 3
    b.missed["median"]["painted, nearest detection off"] = 1
    a.merge(b)
    assert a.false["lane"] == {"nothing there": 5} and a.missed["median"] == {"painted, nearest detection off": 1}


BOUNDARY = int(LandmarkType.VEHICLE_BOUNDARY)


def test_boundary_lines_are_tallied_by_their_outward_offset():
    gts = [seg(BOUNDARY, (-4, 2.5), (4, 2.5), gid=1),       # left: the line 0.3 m inward of it
           seg(BOUNDARY, (-4, -3.0), (4, -3.0), gid=2),     # right: found (0.05 m outward)
           seg(BOUNDARY, (-4, 5.0), (4, 5.0), gid=3)]       # a second left row, no line near it
    dets = det([(BOUNDARY, (-4, 2.2), (4, 2.2)), (BOUNDARY, (-4, -3.05), (4, -3.05)),
                (BOUNDARY, (-4, 6.0), (4, 6.0))])          # false: 1 m outward of the second row
    m = match_frame(dets, gts, RULE)
    assert m.gt_det.tolist() == [-1, 1, -1]
    t = FailureTally()
    tally_frame(t, None, dets, m, RULE)
    b = t.boundary
    assert b["missed"] == {"inward 0.15-0.5 m": 1, "outward > 0.5 m (another row)": 1}
    # the 2.2 m line is nearest to the 2.5 m row (0.3 m inward); the 6.0 m line to the 5.0 m row (1 m outward)
    assert b["false"] == {"inward 0.15-0.5 m": 1, "outward > 0.5 m (another row)": 1}
    assert b["offset_cm"] == {"-30": 1, "5": 1, "100": 1}    # the 5.0 m row's nearest: the 6.0 m line
    text = "\n".join(format_tally(t.to_json()))
    assert "vehicle_boundary" in text and "within 0.15 m in 33 % of 3" in text


def test_a_boundary_line_with_nothing_on_its_side():
    gts = [seg(BOUNDARY, (-4, 2.5), (4, 2.5), gid=1)]
    dets = det([(BOUNDARY, (-4, -3.0), (4, -3.0))])
    t = FailureTally()
    tally_frame(t, None, dets, match_frame(dets, gts, RULE), RULE)
    assert t.boundary["missed"] == {"no line on its side": 1}
    assert t.boundary["false"] == {"no true line on its side": 1} and t.boundary["offset_cm"] == {}

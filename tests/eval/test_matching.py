"""The FD/MD matching rule (linemark/eval/matching.py)."""

import numpy as np
import pytest

from linemark.data.ground_truth import GtLine
from linemark.eval.matching import GtSegment, MatchRule, clip_polyline, gt_segments, match_frame, pair_errors
from linemark.eval.metrics import LineScorer
from linemark.fitting.lines import FittedLine, to_detections
from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType

SPEC = BevSpec()
LANE = LandmarkType.LANE


def det(segments):
    lines = []
    for t, a, b in segments:
        pa, pb = SPEC.ego_to_bev_px(np.array([a, b], float))
        d = (pb - pa) / np.linalg.norm(pb - pa)
        lines.append(FittedLine(LandmarkType(t), pa, d, 0.0, float(np.linalg.norm(pb - pa))))
    return to_detections(lines, SPEC)


def seg(t, a, b, gid=1, visible=10.0):
    return GtSegment(gid, LandmarkType(t), np.array(a, float), np.array(b, float), visible)


def test_pair_errors_parallel_offset():
    g = seg(2, (-5, 2.0), (5, 2.0))
    d = det([(2, (-3, 2.1), (8, 2.1))])
    dist, ang, ov = pair_errors(d.extent_m[0], d.heading_rad[0], g, 0.1)
    assert dist == pytest.approx(0.1, abs=1e-6) and ang == pytest.approx(0, abs=1e-9)
    assert ov == pytest.approx(8.0, abs=1e-6)       # common extent -3 .. 5


def test_threshold_015m_and_3deg():
    g = [seg(2, (-5, 2.0), (5, 2.0))]
    assert match_frame(det([(2, (-5, 2.14), (5, 2.14))]), g).det_gt.tolist() == [0]
    assert match_frame(det([(2, (-5, 2.16), (5, 2.16))]), g).det_gt.tolist() == [-1]
    tilt = np.tan(np.deg2rad(2.9)) * 5
    assert match_frame(det([(2, (-5, 2.0 - tilt), (5, 2.0 + tilt))]), g).det_gt.tolist() == [0]
    tilt = np.tan(np.deg2rad(3.2)) * 0.5
    assert match_frame(det([(2, (-0.5, 2.0 - tilt), (0.5, 2.0 + tilt))]), g).det_gt.tolist() == [-1]


def test_type_must_agree():
    g = [seg(2, (-5, 2.0), (5, 2.0))]
    assert match_frame(det([(3, (-5, 2.0), (5, 2.0))]), g).det_gt.tolist() == [-1]


def test_duplicate_detection_of_a_matched_line_is_false():
    g = [seg(2, (-5, 2.0), (5, 2.0))]
    m = match_frame(det([(2, (-5, 2.05), (5, 2.05)), (2, (-5, 2.0), (5, 2.0))]), g)
    # one to one: the closer detection is the match, the duplicate is a false detection
    assert m.det_gt.tolist() == [-1, 0] and m.gt_det.tolist() == [1]
    assert np.isnan(m.mean_dist_m[0]) and m.mean_dist_m[1] == pytest.approx(0, abs=1e-9)
    sc = LineScorer(SPEC)
    sc.add(0, det([(2, (-5, 2.05), (5, 2.05)), (2, (-5, 2.0), (5, 2.0))]), m)
    lane = sc.counts[LANE]
    assert (lane.detections, lane.false_detections, lane.gt_lines, lane.missed) == (2, 1, 1, 0)
    assert lane.fd_pct == 50.0 and lane.md_pct == 0.0
    assert len(sc.error_array()) == 1                     # one matched pair -> one dC0/dC1 row


def test_one_detection_covers_collinear_pieces_and_double_strokes():
    # one fitted line over two collinear ground-truth pieces (a line interrupted by a cross aisle): both found
    g2 = [seg(2, (-8, 2.0), (-2, 2.0), 1), seg(2, (2, 2.0), (8, 2.0), 2)]
    m2 = match_frame(det([(2, (-8, 2.0), (8, 2.0))]), g2)
    assert m2.det_gt[0] in (0, 1) and m2.gt_det.tolist() == [0, 0]
    sc = LineScorer(SPEC)
    sc.add(0, det([(2, (-8, 2.0), (8, 2.0))]), m2)
    assert (sc.counts[LANE].false_detections, sc.counts[LANE].missed) == (0, 0)
    # the two strokes of a double line, 0.2 m apart, and one fit between them: one landmark found;
    g3 = [seg(2, (-5, 2.0), (5, 2.0), 1), seg(2, (-5, 2.2), (5, 2.2), 2)]
    m3 = match_frame(det([(2, (-5, 2.1), (5, 2.1))]), g3)
    assert m3.gt_det.tolist() == [0, 0] and m3.det_gt[0] in (0, 1)
    # a far detection covers nothing
    m4 = match_frame(det([(2, (-5, 3.0), (5, 3.0))]), g3)
    assert m4.gt_det.tolist() == [-1, -1] and m4.det_gt.tolist() == [-1]


def test_assignment_is_optimal_not_greedy():
    # A is closest to G1 (0.06 m) but also meets G2 (0.08 m); B meets only G1 (0.10 m):
    # greedy-by-distance would give A-G1 and leave B false; the assignment gives A-G2, B-G1
    g = [seg(2, (-5, 2.0), (5, 2.0), 1), seg(2, (-5, 2.14), (5, 2.14), 2)]
    m = match_frame(det([(2, (-5, 2.06), (5, 2.06)), (2, (-5, 1.9), (5, 1.9))]), g)
    assert m.det_gt.tolist() == [1, 0] and m.gt_det.tolist() == [1, 0]
    # among equally many pairs the summed distance is minimal: A 0.06 / 0.08, B 0.07 / 0.07 -> A-G1, B-G2
    m = match_frame(det([(2, (-5, 2.06), (5, 2.06)), (2, (-5, 2.07), (5, 2.07))]), g)
    assert m.det_gt.tolist() == [0, 1]


def test_matching_is_per_type_and_frame_one_to_one():
    g = [seg(2, (-5, 2.0), (5, 2.0), 1), seg(3, (-5, 2.0), (5, 2.0), 2)]
    d = det([(2, (-5, 2.0), (5, 2.0)), (3, (-5, 2.01), (5, 2.01)), (3, (-5, 2.02), (5, 2.02)), (2, (-5, 2.1), (5, 2.1))])
    m = match_frame(d, g)
    assert m.det_gt.tolist() == [0, 1, -1, -1] and m.gt_det.tolist() == [0, 1]
    # each ground-truth line has at most one detection and each detection at most one ground-truth line
    matched = m.det_gt[m.det_gt >= 0]
    assert len(set(matched.tolist())) == len(matched)
    assert all(m.gt_det[j] == i for i, j in enumerate(m.det_gt.tolist()) if j >= 0)


def test_no_common_extent_no_match():
    g = [seg(2, (-5, 2.0), (0, 2.0))]
    assert match_frame(det([(2, (1, 2.0), (6, 2.0))]), g).det_gt.tolist() == [-1]


def test_gt_segments_visibility_from_mask_and_dividers_dropped():
    mask = np.zeros(SPEC.shape, np.uint8)
    lines = [GtLine(1, LANE, [[-20, 1.0], [20, 1.0]]), GtLine(2, LandmarkType.PARKING, [[0, 5], [0, 7]], role="divider"),
             GtLine(3, LandmarkType.VEHICLE_BOUNDARY, [[-2, 3], [2, 3]], width_m=0, role="boundary")]
    # paint only 1.5 m of the lane line in the mask
    uv = SPEC.ego_to_bev_px(np.array([[0.0, 1.0], [1.5, 1.0]])).astype(int)
    mask[uv[1, 1]:uv[0, 1] + 1, uv[0, 0] - 2: uv[0, 0] + 3] = 2
    segs = gt_segments(lines, mask, SPEC)
    assert [s.instance_id for s in segs] == [1, 3]
    assert segs[0].visible_m == pytest.approx(1.6, abs=0.25)
    assert not segs[0].visible_m >= MatchRule().min_visible_m                      # not eligible for MD
    assert segs[1].visible_m == pytest.approx(4.0, abs=0.15)                      # virtual line: inside the BEV
    x0, x1, _, _ = SPEC.extent_m
    assert segs[0].p0[0] >= x0 - 1e-9 and segs[0].p1[0] <= x1 + 1e-9              # clipped to the BEV


def test_clip_polyline_outside():
    assert len(clip_polyline(np.array([[50.0, 0], [60, 0]]), SPEC, 0.1)) == 0

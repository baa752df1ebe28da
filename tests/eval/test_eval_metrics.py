"""Accumulated metrics (linemark/eval/metrics.py, curves.py)."""

import numpy as np
import pytest
from test_matching import SPEC, det, seg

from linemark.eval.curves import error_stats, per_frame_mean, plot_curves
from linemark.eval.matching import match_frame
from linemark.eval.metrics import BoxScorer, LineScorer, SegScorer, box_iou
from linemark.landmarks import LandmarkType
from linemark.structures import VehicleBoxes


def test_fd_md_counts():
    sc = LineScorer(SPEC)
    g = [seg(2, (-5, 2.0), (5, 2.0), 1), seg(2, (-5, -2.0), (5, -2.0), 2), seg(3, (-5, -5), (5, -5), 3, visible=1.0)]
    d = det([(2, (-5, 2.05), (5, 2.05)), (2, (-5, 0.0), (5, 0.0)), (3, (-5, -5), (5, -5))])
    sc.add(0, d, match_frame(d, g))
    lane, med = sc.counts[LandmarkType.LANE], sc.counts[LandmarkType.MEDIAN]
    assert (lane.detections, lane.false_detections, lane.gt_lines, lane.missed) == (2, 1, 2, 1)
    assert lane.fd_pct == 50.0 and lane.md_pct == 50.0
    # the median matches a GT line that is not eligible (1 m visible): correct, but not counted for MD
    assert (med.detections, med.false_detections, med.gt_lines) == (1, 0, 0) and med.md_pct is None
    e = sc.error_array()
    assert len(e) == 1 and e[0, 3] == pytest.approx(0) and e[0, 4] == pytest.approx(0.05 / 0.03, rel=1e-6)


def test_box_iou_and_ap():
    assert box_iou([[0, 0, 10, 10]], [[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]]) == pytest.approx(
        np.array([[1.0, 1 / 3, 0.0]]))
    gt = VehicleBoxes([[0, 0, 10, 10], [20, 0, 30, 10]], [1, 1], [0, 0])
    det_ = VehicleBoxes([[0, 0, 10, 10.5], [50, 50, 60, 60], [20, 0, 30, 10]], [0.9, 0.8, 0.4], [0, 0, 0])
    bs = BoxScorer(0.7)
    bs.add_boxes(det_, gt)
    ap, ar = bs.ap_ar()
    assert ar == 1.0
    assert ap == pytest.approx(0.5 * 1.0 + 0.5 * (2 / 3))
    other_cam = BoxScorer(0.7)
    other_cam.add_boxes(VehicleBoxes([[0, 0, 10, 10]], [1.0], [1]), VehicleBoxes([[0, 0, 10, 10]], [1.0], [0]))
    assert other_cam.ap_ar() == (0.0, 0.0)
    assert BoxScorer(0.7).ap_ar() == (None, None)      # no ground truth: JSON null


def test_box_scorer_uses_the_network_metrics_ignore_regions():
    # the same protocol as linemark.net.metrics: a mostly hidden (occlusion > 0.5) or tiny ground-truth box
    # is an ignore region: not a miss, and a detection on it is neither a TP nor an FP
    from linemark.net.metrics import DetMeter

    gt = VehicleBoxes([[0, 0, 100, 80], [200, 0, 300, 80], [400, 0, 420, 10]], [1, 1, 1], [0, 0, 0])
    occ = np.array([0.1, 0.8, 0.0])                           # the second is mostly hidden, the third tiny
    det_ = VehicleBoxes([[0, 0, 100, 80], [200, 0, 300, 80]], [0.9, 0.8], [0, 0])
    bs = BoxScorer(0.7)
    bs.add_boxes(det_, gt, occ, 480)
    assert bs.num_gt == 1 and bs.ap_ar() == (1.0, 1.0)
    ref = DetMeter(0.7)
    ref.add(det_.boxes_xyxy, det_.scores, det_.camera, gt.boxes_xyxy, gt.camera, np.array([False, True, True]))
    assert (ref.scores, ref.tp, ref.num_gt) == (bs.scores, bs.tp, bs.num_gt)
    plain = BoxScorer(0.7)
    plain.add_boxes(det_, gt)                                 # without occlusion: every box counts
    assert plain.num_gt == 3 and plain.ap_ar()[1] == pytest.approx(2 / 3)


def test_seg_iou():
    s = SegScorer()
    gt = np.array([[0, 1], [2, 2]], np.uint8)
    pred = np.array([[0, 1], [2, 0]], np.uint8)
    s.add(pred, gt)
    iou = s.iou()
    assert iou["parking"] == 1.0 and iou["lane"] == 0.5 and iou["median"] is None
    assert iou["mean_painted"] == pytest.approx(0.75)


def test_error_stats_and_curves(tmp_path):
    st = error_stats(np.arange(101.0))
    assert st["mean"] == 50 and st["p95"] == pytest.approx(95) and st["max"] == 100
    assert error_stats(np.zeros(0))["mean"] is None
    e = np.array([[0, 2, 1, 0.1, 1.0], [0, 2, 2, 0.3, 3.0], [2, 2, 1, 0.2, 2.0]])
    pm = per_frame_mean(e, 4, 3)
    assert pm[0] == 2.0 and np.isnan(pm[1]) and pm[2] == 2.0
    p = tmp_path / "fig.png"
    plot_curves(p, {"raw": e, "filtered": e * 0.5})
    assert p.read_bytes()[:4] == b"\x89PNG"

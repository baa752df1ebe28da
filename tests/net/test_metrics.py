from __future__ import annotations

import numpy as np
import pytest

from linemark.net.metrics import BoxFitMeter, ContactMeter, DetMeter, SegMeter, eval_ignore, pairwise_iou


def test_pairwise_iou_hand_computed():
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]])
    np.testing.assert_allclose(pairwise_iou(a, b)[0], [1.0, 50 / 150, 0.0])


def test_seg_iou_per_class():
    m = SegMeter()
    gt = np.zeros((4, 4), np.uint8)
    gt[0] = 1
    pred = gt.copy()
    pred[1, :2] = 1
    m.add(pred, gt)
    iou = m.iou()
    assert iou[1] == pytest.approx(4 / 6) and np.isnan(iou[2])
    # 4 parking pixels labelled and predicted, 2 more predicted on background
    assert m.precision()[1] == pytest.approx(4 / 6) and m.recall()[1] == 1.0 and np.isnan(m.recall()[2])
    assert m.confusion[0, 1] == 2 and m.confusion.sum() == 16


def test_seg_confusion_counts_each_label_by_predicted_class_and_skips_hidden_paint():
    m = SegMeter()
    gt = np.zeros((2, 5), np.uint8)
    gt[0] = 2                               # five lane pixels ...
    pred = gt.copy()
    pred[0, :2] = 1                         # ... two of them painted parking
    gt[1, 4] = 255                          # hidden paint: not scored, whatever is predicted there
    pred[1, 4] = 3
    m.add(pred, gt)
    f = m.confusion_fractions()
    assert f[2, 2] == pytest.approx(0.6) and f[2, 1] == pytest.approx(0.4) and f[0, 0] == 1.0
    assert m.confusion.sum() == 9 and m.confusion[:, 3].sum() == 0
    assert np.isnan(f[3]).all()             # no median label: its row is undefined
    with pytest.raises(ValueError, match="0..3"):
        m.add(np.full((1, 1), 7, np.uint8), np.zeros((1, 1), np.uint8))


def test_ap_ar_perfect_and_half():
    gt = np.array([[0, 0, 10, 10], [20, 20, 40, 40]], np.float32)
    m = DetMeter()
    m.add(gt, np.array([0.9, 0.8]), np.array([0, 0]), gt, np.array([0, 0]))
    assert m.ap_ar() == (1.0, 1.0)
    m = DetMeter()
    # one good box, one box at IoU < 0.7, one box on the wrong camera
    m.add(np.array([[0, 0, 10, 10], [20, 20, 32, 32], [20, 20, 40, 40]]), np.array([0.9, 0.8, 0.7]),
          np.array([0, 0, 1]), gt, np.array([0, 0]))
    ap, ar = m.ap_ar()
    assert ar == 0.5 and ap == pytest.approx(0.5)


def test_occluded_ground_truth_is_ignored():
    gt = np.array([[0, 0, 10, 10], [20, 20, 40, 40]], np.float32)
    m = DetMeter()
    ign = eval_ignore(gt, np.array([0.0, 0.95]), image_height=192)
    np.testing.assert_array_equal(ign, [True, True])  # first is only 10 px tall (< 12), second hidden
    ign = np.array([False, True])
    m.add(gt[:1], np.array([0.9]), np.array([0]), gt, np.array([0, 0]), ign)
    assert m.ap_ar() == (1.0, 1.0)
    m.add(gt[1:], np.array([0.8]), np.array([0]), gt, np.array([0, 0]), ign)
    assert m.ap_ar()[0] == pytest.approx(0.5)  # second frame: the one visible car missed; hidden match is no FP


def test_contact_meter_pairs_by_iou_and_reports_the_bias():
    m = ContactMeter()
    gt = np.array([[0, 0, 10, 10], [20, 0, 30, 10], [0, 0, 10, 10]], float)
    gt_kp = np.array([[5, 10], [25, 10], [5, 10]], float)
    gt_cam = np.array([0, 0, 1])
    det = np.array([[0, 0, 10, 10], [21, 0, 31, 10], [50, 50, 60, 60], [0, 0, 10, 10]], float)
    det_kp = np.array([[7, 10], [26, 11], [0, 0], [np.nan, np.nan]], float)
    # frame 1: camera 0 pairs (det 0, gt 0) and (det 1, gt 1); det 2 overlaps nothing; camera 1's
    # detection has no key point, so it is not paired
    m.add(det, np.array([0.9, 0.8, 0.7, 0.9]), np.array([0, 0, 0, 1]), det_kp, gt, gt_cam, gt_kp)
    assert m.cameras == [0, 0]
    s = m.summary()
    assert s["n"] == 2
    assert s["du_median"] == pytest.approx(1.5) and s["dv_median"] == pytest.approx(0.5)
    assert s["err_median"] == pytest.approx((2 + np.sqrt(2)) / 2)
    assert m.summary(scale=2.0)["err_median"] == pytest.approx(2 + np.sqrt(2))
    assert np.isnan(ContactMeter().summary()["err_median"])


def test_contact_meter_takes_each_ground_truth_box_once():
    m = ContactMeter()
    gt = np.array([[0, 0, 10, 10]], float)
    det = np.array([[0, 0, 10, 10], [0, 0, 10, 11]], float)
    m.add(det, np.array([0.5, 0.9]), np.array([0, 0]), np.array([[1, 0], [3, 0]], float), gt, np.array([0]),
          np.array([[0, 0]], float))
    assert m.summary()["n"] == 1 and m.summary()["du_median"] == pytest.approx(3.0)   # the higher score wins


def test_box_fit_meter_reports_the_tightness_of_the_found_boxes():
    m = BoxFitMeter()
    gt = np.array([[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10], [0, 0, 10, 10]], float)
    gt_cam = np.array([0, 0, 0, 1])
    ignore = np.array([False, False, True, False])
    # camera 0: a box 1 px too wide on the right (IoU 10/11), one shifted 2 px right (IoU 8/12), one on an
    # ignored car (not paired); camera 1: a box at IoU 0.25 (not paired at 0.5)
    det = np.array([[0, 0, 11, 10], [22, 0, 32, 10], [40, 0, 50, 10], [0, 0, 5, 5]], float)
    m.add(det, np.array([0.9, 0.8, 0.9, 0.9]), np.array([0, 0, 0, 1]), gt, gt_cam, ignore)
    s = m.summary(0.7)
    assert s["n"] == 2
    assert s["iou_median"] == pytest.approx((10 / 11 + 8 / 12) / 2)
    assert s["frac_at"] == pytest.approx(0.5)          # only the first reaches 0.7
    assert s["edge_x1_abs_median"] == pytest.approx(1.0) and s["edge_x2_abs_median"] == pytest.approx(1.5)
    assert s["edge_y1_abs_median"] == 0.0 and s["edge_mae_median"] == pytest.approx(0.0)
    assert s["w_bias"] == pytest.approx(np.sqrt(1.1) - 1) and s["h_bias"] == pytest.approx(0.0)
    assert BoxFitMeter().summary()["n"] == 0 and np.isnan(BoxFitMeter().summary()["iou_median"])


def test_bootstrap_iou_std_resamples_sequences():
    from linemark.net.metrics import bootstrap_iou_std

    good = np.array([[90, 10], [10, 90]])           # class 1: IoU 90 / 110
    bad = np.array([[90, 10], [60, 40]])            # class 1: IoU 40 / 110
    same = bootstrap_iou_std(np.stack([good] * 6))
    assert same.shape == (2,) and np.allclose(same, 0.0)
    mixed = bootstrap_iou_std(np.stack([good, bad] * 3))
    # pooled IoU of class 1 over k good and 6 - k bad sequences; k ~ Binomial(6, 1/2)
    from math import comb
    k = np.arange(7)
    iou = (90 * k + 40 * (6 - k)) / (110 * k + 110 * (6 - k))
    p = np.array([comb(6, int(j)) for j in k]) / 64
    expected = np.sqrt(p @ (iou - p @ iou) ** 2)
    assert mixed[1] == pytest.approx(expected, rel=0.1) and mixed[1] > 0
    assert np.array_equal(mixed, bootstrap_iou_std(np.stack([good, bad] * 3)))   # seeded
    absent = bootstrap_iou_std(np.stack([np.array([[5, 0], [0, 0]])] * 3))
    assert absent[0] == 0.0 and np.isnan(absent[1])   # a class no sequence has: NaN, not 0

from __future__ import annotations

import numpy as np
import pytest

from linemark.net.postprocess import bev_masks, decode_centernet, max_pool3x3, snap_contacts
from linemark.net.targets import centernet_targets


def test_max_pool_matches_definition():
    rng = np.random.default_rng(0)
    h = rng.random((7, 9)).astype(np.float32)
    pad = np.pad(h, 1, constant_values=-np.inf)
    ref = np.max([pad[dy:dy + 7, dx:dx + 9] for dy in range(3) for dx in range(3)], axis=0)
    np.testing.assert_array_equal(max_pool3x3(h), ref)


def test_decode_inverts_targets():
    boxes = np.array([[40.0, 20.0, 84.0, 62.0], [4.0, 50.0, 30.0, 90.0]], np.float32)
    cams = np.array([1, 3])
    t = centernet_targets(boxes, cams, (24, 32), 4)
    d = decode_centernet(t["hm"], t["off"], t["wh"], stride=4, score_threshold=0.5)
    assert len(d) == 2
    np.testing.assert_array_equal(d.camera, [1, 3])
    np.testing.assert_allclose(d.boxes_xyxy, boxes, atol=1e-4)


def test_decode_recovers_contact_keypoints():
    boxes = np.array([[40.0, 20.0, 84.0, 62.0], [4.0, 50.0, 30.0, 90.0]], np.float32)
    contact = np.array([[70.0, 66.0], [np.nan, np.nan]], np.float32)
    t = centernet_targets(boxes, np.array([0, 2]), (24, 32), 4, contact_uv=contact)
    assert t["kp_mask"].sum() == 1  # the unknown key point is not a target
    d = decode_centernet(t["hm"], t["off"], t["wh"], stride=4, score_threshold=0.5, contact=t["kp"],
                         scale_xy=(2.0, 2.0))
    np.testing.assert_allclose(d.contact_uv[0], contact[0] * 2, atol=1e-4)
    # without the head the key points are unknown
    assert np.isnan(decode_centernet(t["hm"], t["off"], t["wh"], stride=4).contact_uv).all()


def test_decode_snaps_regressed_contacts_to_the_contact_heatmap():
    boxes = np.array([[40.0, 20.0, 84.0, 62.0], [4.0, 50.0, 30.0, 90.0]], np.float32)
    contact = np.array([[70.0, 66.0], [17.0, 93.0]], np.float32)
    t = centernet_targets(boxes, np.array([0, 0]), (24, 32), 4, contact_uv=contact)
    rough = t["kp"] + 0.7 * t["kp_mask"]     # the regression off by 0.7 cells (2.8 px) in both axes
    kw = dict(stride=4, score_threshold=0.5, contact=rough, scale_xy=(2.0, 2.0))
    d0 = decode_centernet(t["hm"], t["off"], t["wh"], **kw)
    np.testing.assert_allclose(d0.contact_uv, (contact + 2.8) * 2, atol=1e-4)
    d = decode_centernet(t["hm"], t["off"], t["wh"], kp_heat=t["kp_hm"], kp_off=t["kp_off"], **kw)
    np.testing.assert_allclose(d.contact_uv, contact * 2, atol=1e-4)   # each to its own peak


def test_snap_keeps_the_regression_without_a_peak_in_the_box():
    heat = np.zeros((24, 32), np.float32)
    off = np.zeros((2, 24, 32), np.float32)
    heat[5, 5] = 0.9          # a peak far outside the box
    heat[20, 12] = 0.05       # a peak inside the box, below the threshold
    kp = np.array([[12.0, 18.0]], np.float32)
    box = np.array([[8.0, 10.0, 16.0, 19.0]], np.float32)
    out, moved = snap_contacts(kp, box, heat, off)
    assert not moved.any() and np.array_equal(out, kp)
    heat[20, 13] = 0.4        # a peak just below the box (inside its margin): the nearest candidate
    heat[11, 9] = 0.95        # a stronger one inside, but further from the regressed point
    off[:, 20, 13] = (0.25, 0.5)
    out, moved = snap_contacts(kp, box, heat, off)
    assert moved.all()
    np.testing.assert_allclose(out[0], [13.25, 20.5])


def test_exclusive_snap_gives_each_peak_to_one_box():
    heat = np.zeros((24, 32), np.float32)
    off = np.zeros((2, 24, 32), np.float32)
    heat[10, 10] = heat[10, 14] = 0.9
    kp = np.array([[10.5, 10.0], [11.0, 10.0]], np.float32)       # both nearest to the peak at x = 10
    boxes = np.array([[6.0, 4.0, 16.0, 11.0], [8.0, 4.0, 18.0, 11.0]], np.float32)
    out, moved = snap_contacts(kp, boxes, heat, off, exclusive=True)
    assert moved.all()
    np.testing.assert_allclose(out, [[10.0, 10.0], [14.0, 10.0]])   # the nearer pair first, then the other peak
    shared, _ = snap_contacts(kp, boxes, heat, off)
    np.testing.assert_allclose(shared, [[10.0, 10.0], [10.0, 10.0]])  # CenterNet's rule: both to the same peak


def test_threshold_topk_and_scale():
    hm = np.zeros((1, 1, 10, 10), np.float32)
    hm[0, 0, 2, 2], hm[0, 0, 7, 7], hm[0, 0, 2, 3] = 0.9, 0.4, 0.8  # (2,3) is not a peak (next to 0.9)
    off = np.zeros((1, 2, 10, 10), np.float32)
    wh = np.ones((1, 2, 10, 10), np.float32)
    d = decode_centernet(hm, off, wh, stride=4, score_threshold=0.3)
    np.testing.assert_allclose(d.scores, [0.9, 0.4])
    d = decode_centernet(hm, off, wh, stride=4, score_threshold=0.3, top_k=1, scale_xy=(2.0, 0.5))
    assert len(d) == 1
    np.testing.assert_allclose(d.boxes_xyxy[0], [(8 - 2) * 2, (8 - 2) * 0.5, (8 + 2) * 2, (8 + 2) * 0.5])


def test_bev_masks_resize_and_argmax():
    p = np.zeros((4, 6, 4), np.float32)
    p[0] = 1
    p[:, :, 3] = 0
    p[2, :, 3] = 1
    m = bev_masks(p, (12, 8))
    assert m.probs.shape == (4, 12, 8) and m.labels.shape == (12, 8)
    assert (m.labels[:, 0] == 0).all() and (m.labels[:, -1] == 2).all()


def test_argmax_classes_matches_numpy_with_first_max_on_ties():
    from linemark.net.postprocess import argmax_classes

    rng = np.random.default_rng(3)
    p = rng.random((4, 30, 20)).astype(np.float32)
    p[2, :4] = p[1, :4]            # ties: the first class wins, as in argmax
    np.testing.assert_array_equal(argmax_classes(p), p.argmax(0))


def test_to_network_is_the_documented_normalisation():
    from linemark.net.preprocess import to_network

    im = np.random.default_rng(4).integers(0, 256, (2, 6, 8, 3), dtype=np.uint8)
    x = to_network(im, (0.4, 0.5, 0.6), (0.2, 0.25, 0.3))
    ref = (im.astype(np.float32) * np.float32(1 / 255) - np.array([0.4, 0.5, 0.6], np.float32)) / np.array([0.2, 0.25, 0.3], np.float32)
    assert x.shape == (2, 3, 6, 8) and x.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(x, np.moveaxis(ref, -1, -3))


@pytest.mark.parametrize("shape", [(4, 1, 1), (4, 1, 7), (2, 5, 1), (1, 3, 3), (4, 600, 480)])
def test_argmax_classes_on_small_and_degenerate_shapes(shape):
    from linemark.net.postprocess import argmax_classes

    p = np.random.default_rng(1).random(shape).astype(np.float32)
    p[:, ::2] = np.round(p[:, ::2] * 2) / 2                 # many ties
    got = argmax_classes(p)
    assert got.dtype == np.uint8 and got.shape == shape[1:]
    np.testing.assert_array_equal(got, p.argmax(0))

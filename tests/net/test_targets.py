from __future__ import annotations

import numpy as np

from linemark.net.targets import centernet_targets, draw_gaussian, gaussian_radius


def test_peak_offset_and_size_at_centre():
    t = centernet_targets(np.array([[40.0, 20.0, 80.0, 60.0]]), np.array([2]), (24, 32), stride=4)
    hm = t["hm"][2, 0]
    cy, cx = np.unravel_index(hm.argmax(), hm.shape)
    assert (cx, cy) == (15, 10) and hm[cy, cx] == 1.0
    assert t["reg_mask"][2, 0, 10, 15] == 1 and t["reg_mask"].sum() == 1
    np.testing.assert_allclose(t["off"][2, :, 10, 15], [0.0, 0.0])
    np.testing.assert_allclose(t["wh"][2, :, 10, 15], [10.0, 10.0])
    assert t["hm"][[0, 1, 3]].max() == 0


def test_subpixel_offset():
    t = centernet_targets(np.array([[41.0, 21.0, 83.0, 63.0]]), np.array([0]), (24, 32), stride=4)
    ys, xs = np.nonzero(t["reg_mask"][0, 0])
    np.testing.assert_allclose(t["off"][0, :, ys[0], xs[0]], [(41 + 83) / 8 - xs[0], (21 + 63) / 8 - ys[0]])


def test_contact_offset_target_and_reach():
    boxes = np.array([[40.0, 20.0, 80.0, 60.0], [0.0, 0.0, 20.0, 20.0]])
    contact = np.array([[62.0, 66.0], [120.0, 10.0]])    # the second is > 1.5 box sizes away: not learnt
    t = centernet_targets(boxes, np.array([1, 0]), (24, 32), 4, contact_uv=contact)
    np.testing.assert_allclose(t["kp"][1, :, 10, 15], [62 / 4 - 15, 66 / 4 - 10])
    assert t["kp_mask"][1, 0, 10, 15] == 1 and t["kp_mask"].sum() == 1


def test_boxes_outside_or_degenerate_are_skipped():
    t = centernet_targets(np.array([[-50.0, -50, -10, -10], [5, 5, 5.2, 9]]), np.array([0, 1]), (24, 32), 4)
    assert t["hm"].max() == 0 and t["reg_mask"].sum() == 0


def test_gaussian_radius_grows_with_size_and_clips_at_border():
    assert gaussian_radius(10, 10) < gaussian_radius(20, 20)
    hm = np.zeros((5, 5), np.float32)
    draw_gaussian(hm, 0, 0, 3)
    assert hm[0, 0] == 1.0 and 0 < hm[0, 2] < 1


def test_ignored_boxes_become_ignore_regions():
    boxes = np.array([[40.0, 20.0, 80.0, 60.0], [0, 0, 16, 16]], np.float32)
    t = centernet_targets(boxes, np.array([0, 0]), (24, 32), 4, ignore=np.array([False, True]))
    assert t["reg_mask"].sum() == 1
    assert t["hm_ignore"][0, 0, :4, :4].all() and t["hm_ignore"][0, 0, 10, 15] == 0


def test_contact_heatmap_peaks_at_every_known_contact_point():
    boxes = np.array([[40.0, 20.0, 80.0, 60.0], [0.0, 0.0, 20.0, 20.0], [60.0, 40.0, 100.0, 80.0]])
    contact = np.array([[62.0, 66.0], [120.0, 10.0], [np.nan, np.nan]])   # far from its box, unknown
    t = centernet_targets(boxes, np.array([1, 0, 1]), (24, 32), 4, contact_uv=contact)
    # a peak of 1 at each known contact cell (also the far one: the heatmap has no reach limit), none else
    assert t["kp_hm"][1, 0, 16, 15] == 1.0 and t["kp_hm"][0, 0, 2, 30] == 1.0
    assert (t["kp_hm"] == 1.0).sum() == 2 and t["kp_reg_mask"].sum() == 2
    np.testing.assert_allclose(t["kp_off"][1, :, 16, 15], [62 / 4 - 15, 66 / 4 - 16])
    # its Gaussian has the radius of its box (as CenterNet's pose joints)
    r = int(gaussian_radius(10.0, 10.0))
    assert t["kp_hm"][1, 0, 16, 15 + r] > 0 and t["kp_hm"][1, 0, 16, 15 + r + 1] == 0


def test_contact_outside_the_view_has_no_heatmap_target():
    t = centernet_targets(np.array([[40.0, 60.0, 80.0, 94.0]]), np.array([0]), (24, 32), 4,
                          contact_uv=np.array([[60.0, 99.0]]))   # below the 96-px view
    assert t["kp_hm"].max() == 0 and t["kp_reg_mask"].sum() == 0
    assert t["kp_mask"].sum() == 1   # the regressed offset still learns it

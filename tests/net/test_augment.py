from __future__ import annotations

import numpy as np

from linemark.net.augment import mirror, photometric


def test_mirror_swaps_sides_and_flips_boxes():
    rng = np.random.default_rng(0)
    fish = rng.integers(0, 255, (4, 6, 8, 3), dtype=np.uint8)
    bev = rng.integers(0, 255, (5, 4, 3), dtype=np.uint8)
    mask = rng.integers(0, 4, (5, 4), dtype=np.uint8)
    boxes = np.array([[1, 1, 3, 4], [0, 0, 8, 6]], np.float32)
    cams = np.array([2, 0])
    f, b, m, bx, c = mirror(fish, bev, mask, boxes, cams)
    np.testing.assert_array_equal(f[0], fish[0, :, ::-1])
    np.testing.assert_array_equal(f[2], fish[3, :, ::-1])
    np.testing.assert_array_equal(b, bev[:, ::-1])
    np.testing.assert_array_equal(m, mask[:, ::-1])
    np.testing.assert_array_equal(c, [3, 0])
    np.testing.assert_allclose(bx, [[5, 1, 7, 4], [0, 0, 8, 6]])
    f2, b2, m2, bx2, c2 = mirror(f, b, m, bx, c)  # involution
    np.testing.assert_array_equal(f2, fish)
    np.testing.assert_allclose(bx2, boxes)
    kp = np.array([[2.0, 5.0], [np.nan, np.nan]], np.float32)
    *_, kp2 = mirror(fish, bev, mask, boxes, cams, kp)
    np.testing.assert_allclose(kp2[0], [6.0, 5.0])
    assert np.isnan(kp2[1]).all()


def test_photometric_changes_but_keeps_shape_and_dtype():
    rng = np.random.default_rng(1)
    fish = np.full((4, 6, 8, 3), 120, np.uint8)
    bev = np.full((5, 4, 3), 120, np.uint8)
    f, b = photometric(fish, bev, rng)
    assert f.shape == fish.shape and f.dtype == np.uint8 and b.shape == bev.shape
    outs = [photometric(fish, bev, np.random.default_rng(s))[1].mean() for s in range(8)]
    assert np.std(outs) > 3  # it actually varies

"""linemark.data.frame_io: RGB decoding."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from linemark.data.frame_io import decode_image, encode_image
from linemark.errors import ImageError


@pytest.mark.parametrize("ext", [".jpg", ".png"])
def test_decode_gives_rgb_equal_to_the_bgr_path(ext):
    rng = np.random.default_rng(3)
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[..., 0] = 200  # a red image with texture: a channel swap cannot go unnoticed
    rgb[..., 1:] = rng.integers(0, 60, (48, 64, 2), dtype=np.uint8)
    data = encode_image(rgb, ext)
    got = decode_image(data, f"x{ext}")
    ref = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert got.shape == (48, 64, 3) and got.dtype == np.uint8
    assert np.array_equal(got, ref)
    assert got[..., 0].mean() > 150 > got[..., 2].mean()
    if ext == ".png":
        assert np.array_equal(got, rgb)


def test_decode_grey_and_corrupt():
    g = np.arange(48 * 64, dtype=np.uint8).reshape(48, 64)
    assert np.array_equal(decode_image(encode_image(g, ".png"), "g.png", grey=True), g)
    with pytest.raises(ImageError, match="bad.jpg: image file is corrupt"):
        decode_image(b"not an image", "bad.jpg")

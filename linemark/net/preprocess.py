"""Input normalisation shared by training and the runtime (torch-free), so both see identical tensors."""

from __future__ import annotations

import cv2
import numpy as np


def to_network(images: np.ndarray, mean: tuple[float, ...], std: tuple[float, ...]) -> np.ndarray:
    """(..., H, W, 3) uint8 RGB -> (..., 3, H, W) float32 ``(x / 255 - mean) / std``."""
    # channels first while still uint8 (a quarter of the bytes to move), then the arithmetic in place:
    # the same float32 operations in the same order as (x * (1/255) - mean) / std
    x = np.ascontiguousarray(np.moveaxis(np.asarray(images), -1, -3), dtype=np.float32)
    x *= np.float32(1.0 / 255.0)
    x -= np.asarray(mean, np.float32)[:, None, None]
    x /= np.asarray(std, np.float32)[:, None, None]
    return x


def resize_for_network(img: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """An image (H, W, 3) -> the network's input size ``size_hw`` (H, W): area-resized when shrinking,
    bilinear when growing, unchanged at that size. The runtime (views and BEV) and the training cache
    (the stitched BEV) both use this one function."""
    bh, bw = size_hw
    if img.shape[:2] == (bh, bw):
        return img
    shrink = img.shape[0] > bh or img.shape[1] > bw
    return cv2.resize(img, (bw, bh), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

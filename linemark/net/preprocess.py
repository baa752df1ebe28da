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


def network_bev(bev: np.ndarray, bev_size: tuple[int, int]) -> np.ndarray:
    """A stitched BEV (H, W, 3) -> the network's BEV input (bev_size (H, W)): area-resized when shrinking,
    bilinear when growing. The runtime and the training cache both use this one function."""
    bh, bw = bev_size
    if bev.shape[:2] == (bh, bw):
        return bev
    shrink = bev.shape[0] > bh or bev.shape[1] > bw
    return cv2.resize(bev, (bw, bh), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

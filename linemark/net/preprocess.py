"""Input normalisation shared by training and the runtime (torch-free), so both see identical tensors."""

from __future__ import annotations

import numpy as np


def to_network(images: np.ndarray, mean: tuple[float, ...], std: tuple[float, ...]) -> np.ndarray:
    """(..., H, W, 3) uint8 RGB -> (..., 3, H, W) float32 ``(x / 255 - mean) / std``."""
    x = np.asarray(images, dtype=np.float32) * (1.0 / 255.0)
    x = (x - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)
    return np.ascontiguousarray(np.moveaxis(x, -1, -3))

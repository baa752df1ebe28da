"""Hand-made BEV masks for the fitting tests (cv2-drawn lines of a given width)."""

from __future__ import annotations

import cv2
import numpy as np


def line_mask(shape, segments, width=5):
    """(H, W) bool with each ((u0, v0), (u1, v1)) segment drawn ``width`` px wide."""
    m = np.zeros(shape, np.uint8)
    for (a, b) in segments:
        cv2.line(m, tuple(int(x) for x in a), tuple(int(x) for x in b), 1, width)
    return m.astype(bool)


def labels_from(shape, **segments_by_class):
    """(H, W) uint8 class ids: keyword = class id as 'c1', 'c2', ... -> list of segments."""
    lab = np.zeros(shape, np.uint8)
    for key, segs in segments_by_class.items():
        lab[line_mask(shape, segs)] = int(key[1:])
    return lab

"""Post-processing of the network outputs in numpy (torch-free): CenterNet decoding, BEV masks.

CenterNet (Zhou et al. 2019): a heatmap pixel is a detection when it equals the 3x3 max-pool of the
heatmap (a peak), among the top-K scores and above the score threshold; its box is
``(x + off_x +/- w/2, y + off_y +/- h/2) * stride`` in input pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from linemark.structures import BevMasks, VehicleBoxes


def max_pool3x3(heat: np.ndarray) -> np.ndarray:
    """(h, w) -> (h, w) 3x3 max filter with -inf padding (same as ``F.max_pool2d(k=3, s=1, p=1)``)."""
    return cv2.dilate(heat.astype(np.float32), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                      borderValue=-np.inf)


def decode_centernet(heat: np.ndarray, off: np.ndarray, wh: np.ndarray, stride: int, top_k: int = 50,
                     score_threshold: float = 0.3, scale_xy: tuple[float, float] = (1.0, 1.0),
                     image_wh: tuple[int, int] | None = None, contact: np.ndarray | None = None) -> VehicleBoxes:
    """Heads of V views -> boxes.

    ``heat`` (V, 1, h, w) sigmoid scores, ``off``/``wh`` (V, 2, h, w); ``stride`` network output stride;
    ``scale_xy`` multiplies the box coordinates (network input -> caller's image pixels);
    ``image_wh`` clips to the caller's image; ``contact`` (V, 2, h, w) the key-point offset head (from
    the peak cell, output-stride pixels) gives each box's ``contact_uv`` (NaN without it). Returns :class:`VehicleBoxes` (camera = view index),
    sorted by camera then descending score.
    """
    parts = []
    V = heat.shape[0]
    for v in range(V):
        h = heat[v, 0]
        peaks = (h == max_pool3x3(h)) & (h >= score_threshold)
        ys, xs = np.nonzero(peaks)
        if len(ys) == 0:
            continue
        sc = h[ys, xs]
        order = np.argsort(-sc, kind="stable")[:top_k]
        ys, xs, sc = ys[order], xs[order], sc[order]
        cx = (xs + off[v, 0, ys, xs]) * stride
        cy = (ys + off[v, 1, ys, xs]) * stride
        bw, bh = np.maximum(wh[v, 0, ys, xs], 0) * stride, np.maximum(wh[v, 1, ys, xs], 0) * stride
        b = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 1)
        b *= np.array([scale_xy[0], scale_xy[1], scale_xy[0], scale_xy[1]], np.float32)
        if image_wh is not None:
            b[:, 0::2] = np.clip(b[:, 0::2], 0, image_wh[0])
            b[:, 1::2] = np.clip(b[:, 1::2], 0, image_wh[1])
        kp = None
        if contact is not None:
            kp = np.stack([(xs + contact[v, 0, ys, xs]) * stride * scale_xy[0],
                           (ys + contact[v, 1, ys, xs]) * stride * scale_xy[1]], 1).astype(np.float32)
        parts.append(VehicleBoxes(b.astype(np.float32), sc, np.full(len(sc), v, np.int8), contact_uv=kp))
    return VehicleBoxes.concat(parts)


def bev_masks(probs: np.ndarray, out_hw: tuple[int, int] | None = None) -> BevMasks:
    """(C, H, W) softmax probabilities -> :class:`BevMasks`, bilinearly resized to ``out_hw`` (H, W) if given."""
    p = np.asarray(probs, np.float32)
    if out_hw is not None and tuple(out_hw) != p.shape[1:]:
        p = np.stack([cv2.resize(c, (out_hw[1], out_hw[0]), interpolation=cv2.INTER_LINEAR) for c in p])
    return BevMasks(probs=np.ascontiguousarray(p), labels=argmax_classes(p))


def argmax_classes(p: np.ndarray) -> np.ndarray:
    """(C, H, W) -> (H, W) uint8 index of the largest value, the first on ties: ``p.argmax(0)`` without
    its strided reduction over the class axis. With cv2's vectorised per-plane operations: the maximum
    over the classes, then per class ``c`` where it attains it and 255 elsewhere, and the minimum of those
    (the first class on ties). NaN compares unequal, so a pixel with a NaN maximum gets 255 (argmax gives
    the NaN's class); the network's probabilities are finite."""
    p = np.asarray(p)
    if p.shape[0] > 255:
        return p.argmax(0).astype(np.uint8)
    planes = [np.ascontiguousarray(p[c], np.float32) for c in range(p.shape[0])]
    best = planes[0]
    for q in planes[1:]:
        best = cv2.max(best, q)
    lab = None
    for c, q in enumerate(planes):
        t = ~cv2.compare(q, best, cv2.CMP_EQ) | np.uint8(c)      # numpy: cv2 reads a scalar as a 4-vector
        lab = t if lab is None else np.minimum(lab, t, out=lab)
    return lab

"""Post-processing of the network outputs in numpy (torch-free): CenterNet decoding, BEV masks.

CenterNet (Zhou et al. 2019): a heatmap pixel is a detection when it equals the 3x3 max-pool of the
heatmap (a peak), among the top-K scores and above the score threshold; its box is
``(x + off_x +/- w/2, y + off_y +/- h/2) * stride`` in input pixels. A box's ground-contact key point is
regressed from its peak cell; with the contact heatmap it then snaps to the nearest contact-heatmap peak
inside the box (CenterNet's pose variant, Zhou et al. 2019, who snap each regressed joint to the closest
detected joint of its kind within the object's bounding box):
:func:`snap_contacts`.
"""

from __future__ import annotations

import cv2
import numpy as np

from linemark.structures import BevMasks, VehicleBoxes


def max_pool3x3(heat: np.ndarray) -> np.ndarray:
    """(h, w) -> (h, w) 3x3 max filter with -inf padding (same as ``F.max_pool2d(k=3, s=1, p=1)``)."""
    return cv2.dilate(heat.astype(np.float32), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                      borderValue=-np.inf)


KP_THRESHOLD = 0.1  # contact-heatmap peaks a regressed key point may snap to (CenterNet pose's 0.1; see snap_contacts)
KP_TOP_K = 100      # contact-heatmap peaks considered per view
KP_BOX_MARGIN = 0.1  # the box a key point snaps within, grown by this fraction of its size (+ 1 cell) per side


def heatmap_peaks(heat: np.ndarray, threshold: float, top_k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h, w) scores -> (ys, xs, scores) of the 3x3 peaks >= ``threshold``, the ``top_k`` best, best first."""
    peaks = (heat == max_pool3x3(heat)) & (heat >= threshold)
    ys, xs = np.nonzero(peaks)
    sc = heat[ys, xs]
    order = np.argsort(-sc, kind="stable")[:top_k]
    return ys[order], xs[order], sc[order]


def snap_contacts(kp: np.ndarray, boxes: np.ndarray, kp_heat: np.ndarray, kp_off: np.ndarray,
                  threshold: float = KP_THRESHOLD, top_k: int = KP_TOP_K,
                  margin: float = KP_BOX_MARGIN, reach: float | None = None,
                  exclusive: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Regressed key points (N, 2) and their boxes (N, 4) XYXY, both in output-stride pixels of one view,
    and that view's contact heatmap (h, w) scores and offset (2, h, w) -> (N, 2) key points, each moved
    to the nearest heatmap peak (+ its sub-pixel offset) inside its box grown by ``margin`` of its size
    and one cell per side (and, with ``reach``, within that many cells of the regressed point; on the
    validation caches no reach from 0.75 to 4 cells cut the tail of the errors, so the default has none),
    and (N,) bool: which ones moved (the others keep the regressed point).

    ``exclusive``: one box per peak, pairs taken by increasing distance, so that two overlapping boxes of
    a parked row do not both snap to the nearer car's point. On the validation caches, with the ninth
    run's model, it lowered the pixel error (median / p90, network input px: no snap 3.12 / 9.57;
    CenterNet's rule, the default here: nearest peak, threshold 0.1, 2.59 / 11.10; exclusive at 0.4
    2.42 / 9.11), but through the pipeline the boundary line got worse (held-out `default` FD / MD 51.0 /
    46.8 % against 40.9 / 32.9 with CenterNet's rule), so the default is CenterNet's (``docs/model_card.md``)."""
    kp = np.asarray(kp, np.float32).reshape(-1, 2)
    ys, xs, _ = heatmap_peaks(kp_heat, threshold, top_k)
    moved = np.zeros(len(kp), bool)
    if len(ys) == 0 or len(kp) == 0:
        return kp, moved
    cand = np.stack([xs + kp_off[0, ys, xs], ys + kp_off[1, ys, xs]], 1).astype(np.float32)   # (K, 2)
    b = np.asarray(boxes, np.float32).reshape(-1, 4)
    gx = margin * (b[:, 2] - b[:, 0]) + 1.0
    gy = margin * (b[:, 3] - b[:, 1]) + 1.0
    inside = ((cand[None, :, 0] >= (b[:, 0] - gx)[:, None]) & (cand[None, :, 0] <= (b[:, 2] + gx)[:, None])
              & (cand[None, :, 1] >= (b[:, 1] - gy)[:, None]) & (cand[None, :, 1] <= (b[:, 3] + gy)[:, None]))
    d2 = ((kp[:, None, :] - cand[None]) ** 2).sum(-1)
    d2[~inside | ~np.isfinite(d2)] = np.inf
    if reach is not None:
        d2[d2 > reach * reach] = np.inf
    if exclusive:   # one box per peak: pairs by increasing distance, each box and peak used once
        k = np.zeros(len(kp), np.int64)
        moved = np.zeros(len(kp), bool)
        used = np.zeros(len(cand), bool)
        flat = np.argsort(d2, axis=None, kind="stable")
        for f in flat[: int(np.isfinite(d2).sum())].tolist():
            i, j = divmod(f, len(cand))
            if not moved[i] and not used[j]:
                k[i], moved[i], used[j] = j, True, True
    else:
        k = d2.argmin(1)
        moved = np.isfinite(d2[np.arange(len(kp)), k])
    out = kp.copy()
    out[moved] = cand[k[moved]]
    return out, moved


def decode_centernet(heat: np.ndarray, off: np.ndarray, wh: np.ndarray, stride: int, top_k: int = 50,
                     score_threshold: float = 0.3, scale_xy: tuple[float, float] = (1.0, 1.0),
                     image_wh: tuple[int, int] | None = None, contact: np.ndarray | None = None,
                     kp_heat: np.ndarray | None = None, kp_off: np.ndarray | None = None) -> VehicleBoxes:
    """Heads of V views -> boxes.

    ``heat`` (V, 1, h, w) sigmoid scores, ``off``/``wh`` (V, 2, h, w); ``stride`` network output stride;
    ``scale_xy`` multiplies the box coordinates (network input -> caller's image pixels);
    ``image_wh`` clips to the caller's image; ``contact`` (V, 2, h, w) the key-point offset head (from
    the peak cell, output-stride pixels) gives each box's ``contact_uv`` (NaN without it); ``kp_heat``
    (V, 1, h, w) sigmoid scores and ``kp_off`` (V, 2, h, w), the contact heatmap, snap it
    (:func:`snap_contacts`). Returns :class:`VehicleBoxes` (camera = view index),
    sorted by camera then descending score.
    """
    parts = []
    V = heat.shape[0]
    for v in range(V):
        ys, xs, sc = heatmap_peaks(heat[v, 0], score_threshold, top_k)
        if len(ys) == 0:
            continue
        cx = xs + off[v, 0, ys, xs]     # output-stride pixels
        cy = ys + off[v, 1, ys, xs]
        bw, bh = np.maximum(wh[v, 0, ys, xs], 0), np.maximum(wh[v, 1, ys, xs], 0)
        b_out = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 1)
        b = b_out * stride
        b *= np.array([scale_xy[0], scale_xy[1], scale_xy[0], scale_xy[1]], np.float32)
        if image_wh is not None:
            b[:, 0::2] = np.clip(b[:, 0::2], 0, image_wh[0])
            b[:, 1::2] = np.clip(b[:, 1::2], 0, image_wh[1])
        kp = None
        if contact is not None:
            kp = np.stack([xs + contact[v, 0, ys, xs], ys + contact[v, 1, ys, xs]], 1).astype(np.float32)
            if kp_heat is not None and kp_off is not None:
                kp, _ = snap_contacts(kp, b_out, kp_heat[v, 0], kp_off[v])
            kp = (kp * stride * np.array(scale_xy, np.float32)).astype(np.float32)
        parts.append(VehicleBoxes(b.astype(np.float32), sc, np.full(len(sc), v, np.int8), contact_uv=kp))
    return VehicleBoxes.concat(parts)


def bev_masks(probs: np.ndarray, out_hw: tuple[int, int] | None = None,
              class_weights: tuple[float, ...] | None = None) -> BevMasks:
    """(C, H, W) softmax probabilities -> :class:`BevMasks`, bilinearly resized to ``out_hw`` (H, W) if given.
    ``class_weights`` (C,): the labels are ``argmax_c(w_c * p_c)`` (the model's calibration,
    :mod:`linemark.net.calibration`); the probabilities are kept as they are."""
    p = np.asarray(probs, np.float32)
    if out_hw is not None and tuple(out_hw) != p.shape[1:]:
        p = np.stack([cv2.resize(c, (out_hw[1], out_hw[0]), interpolation=cv2.INTER_LINEAR) for c in p])
    return BevMasks(probs=np.ascontiguousarray(p), labels=argmax_classes(p, class_weights))


def argmax_classes(p: np.ndarray, weights: tuple[float, ...] | None = None) -> np.ndarray:
    """(C, H, W) -> (H, W) uint8 index of the largest value, the first on ties: ``p.argmax(0)`` without
    its strided reduction over the class axis. With cv2's vectorised per-plane operations: the maximum
    over the classes, then per class ``c`` where it attains it and 255 elsewhere, and the minimum of those
    (the first class on ties). NaN compares unequal, so a pixel with a NaN maximum gets 255 (argmax gives
    the NaN's class); the network's probabilities are finite. ``weights`` (C,): of ``w_c * p_c`` instead."""
    p = np.asarray(p)
    if weights is not None:
        if len(weights) != p.shape[0]:
            raise ValueError(f"argmax_classes: {len(weights)} weights for {p.shape[0]} classes")
        if all(w == 1.0 for w in weights):
            weights = None
    if p.shape[0] > 255:
        q = p if weights is None else p * np.asarray(weights, p.dtype)[:, None, None]
        return q.argmax(0).astype(np.uint8)
    planes = [np.ascontiguousarray(p[c], np.float32) for c in range(p.shape[0])]
    if weights is not None:
        planes = [q if w == 1.0 else q * np.float32(w) for q, w in zip(planes, weights, strict=True)]
    best = planes[0]
    for q in planes[1:]:
        best = cv2.max(best, q)
    lab = None
    for c, q in enumerate(planes):
        t = ~cv2.compare(q, best, cv2.CMP_EQ) | np.uint8(c)      # numpy: cv2 reads a scalar as a 4-vector
        lab = t if lab is None else np.minimum(lab, t, out=lab)
    return lab

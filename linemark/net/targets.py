"""CenterNet training targets from vehicle boxes (numpy, torch-free; Zhou et al. 2019, §3-4).

For each box on a view: its centre at output stride ``s`` splats a Gaussian on the heatmap (radius from
the box size, CornerNet's ``gaussian_radius`` with min overlap 0.7), the sub-pixel remainder is the
offset target and the box size in output pixels is the ``wh`` target, both stored densely at the centre
pixel with a mask. The ground-contact key point of each box gets the same treatment as the pose variant's
joints: an offset from the centre cell (``kp``) and, for the contact heatmap, its own Gaussian (radius of
its box) with its sub-pixel remainder (``kp_hm``, ``kp_off``, ``kp_reg_mask``).
"""

from __future__ import annotations

import numpy as np

KP_MAX_REACH = 1.5  # contact key points further than this many box sizes from the centre are not learnt


def gaussian_radius(h: float, w: float, min_overlap: float = 0.7) -> float:
    """CornerNet radius (output pixels) such that corners moved by it keep IoU >= ``min_overlap``."""
    a1, b1 = 1.0, h + w
    c1 = w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + np.sqrt(b1 ** 2 - 4 * a1 * c1)) / 2
    a2, b2 = 4.0, 2 * (h + w)
    c2 = (1 - min_overlap) * w * h
    r2 = (b2 + np.sqrt(b2 ** 2 - 4 * a2 * c2)) / 2
    a3, b3 = 4 * min_overlap, -2 * min_overlap * (h + w)
    c3 = (min_overlap - 1) * w * h
    r3 = (b3 + np.sqrt(b3 ** 2 - 4 * a3 * c3)) / 2
    return float(min(r1, r2, r3))


def draw_gaussian(heatmap: np.ndarray, cx: int, cy: int, radius: int) -> None:
    """Max-splat a Gaussian of sigma = (2r+1)/6 at integer (cx, cy) into (h, w) ``heatmap`` in place."""
    d = 2 * radius + 1
    sigma = d / 6.0
    y, x = np.ogrid[-radius:radius + 1, -radius:radius + 1]
    g = np.exp(-(x * x + y * y) / (2 * sigma * sigma))
    h, w = heatmap.shape
    l, r = min(cx, radius), min(w - cx, radius + 1)
    t, b = min(cy, radius), min(h - cy, radius + 1)
    if l + r <= 0 or t + b <= 0:
        return
    patch = heatmap[cy - t:cy + b, cx - l:cx + r]
    np.maximum(patch, g[radius - t:radius + b, radius - l:radius + r], out=patch)


def centernet_targets(boxes_xyxy: np.ndarray, camera: np.ndarray, out_hw: tuple[int, int], stride: int,
                      num_views: int = 4, ignore: np.ndarray | None = None,
                      contact_uv: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Boxes (N, 4) XYXY in input pixels with camera index (N,) -> dense targets for ``num_views`` views.

    ``ignore`` (N,) bool marks boxes that are neither positives nor negatives (tiny or mostly hidden
    cars): their rectangle goes into ``hm_ignore`` where no positive Gaussian is.
    ``contact_uv`` (N, 2) input pixels (NaN = unknown): the ground-contact key point of each box; its
    target ``kp`` is the offset from the box's centre cell to it (output-stride pixels, like CenterNet's
    keypoint offsets), with ``kp_mask`` where it is known and within ``KP_MAX_REACH`` box sizes.
    Returns ``hm`` (V, 1, h, w) float32, ``off``, ``wh`` and ``kp`` (V, 2, h, w) float32 (output-stride
    pixels), ``reg_mask``/``kp_mask`` (V, 1, h, w) float32 (1 at box centres), ``hm_ignore`` (V, 1, h, w);
    the contact heatmap's ``kp_hm`` (V, 1, h, w) (a Gaussian at every known contact point inside the view),
    ``kp_off`` (V, 2, h, w) (its sub-pixel remainder) and ``kp_reg_mask`` (V, 1, h, w) (1 at its cell).
    """
    h, w = out_hw
    boxes_xyxy = np.asarray(boxes_xyxy, np.float32).reshape(-1, 4)
    camera = np.asarray(camera).reshape(-1)
    ign = np.zeros(len(camera), bool) if ignore is None else np.asarray(ignore, bool).reshape(-1)
    hm_ignore = np.zeros((num_views, 1, h, w), np.float32)
    for (x0, y0, x1, y1), cam in zip(boxes_xyxy[ign] / stride, camera[ign], strict=False):
        c0, r0 = max(0, int(np.floor(x0))), max(0, int(np.floor(y0)))
        c1, r1 = min(w, int(np.ceil(x1))), min(h, int(np.ceil(y1)))
        if c1 > c0 and r1 > r0:
            hm_ignore[cam, 0, r0:r1, c0:c1] = 1.0
    kp_all = (np.full((len(camera), 2), np.nan, np.float32) if contact_uv is None
              else np.asarray(contact_uv, np.float32).reshape(-1, 2))
    boxes_xyxy, camera, kp_all = boxes_xyxy[~ign], camera[~ign], kp_all[~ign] / stride
    hm = np.zeros((num_views, 1, h, w), np.float32)
    off = np.zeros((num_views, 2, h, w), np.float32)
    wh = np.zeros((num_views, 2, h, w), np.float32)
    mask = np.zeros((num_views, 1, h, w), np.float32)
    kp = np.zeros((num_views, 2, h, w), np.float32)
    kp_mask = np.zeros((num_views, 1, h, w), np.float32)
    kp_hm = np.zeros((num_views, 1, h, w), np.float32)
    kp_off = np.zeros((num_views, 2, h, w), np.float32)
    kp_reg = np.zeros((num_views, 1, h, w), np.float32)
    b = np.asarray(boxes_xyxy, np.float32).reshape(-1, 4) / stride
    for (x0, y0, x1, y1), cam, q in zip(b, np.asarray(camera).reshape(-1), kp_all, strict=False):
        bw, bh = x1 - x0, y1 - y0
        if bw <= 0.5 or bh <= 0.5:
            continue
        r = max(0, int(gaussian_radius(bh, bw)))
        if np.all(np.isfinite(q)):
            qi = np.floor(q).astype(int)
            if 0 <= qi[0] < w and 0 <= qi[1] < h:
                draw_gaussian(kp_hm[cam, 0], int(qi[0]), int(qi[1]), r)
                kp_off[cam, :, qi[1], qi[0]] = q - qi
                kp_reg[cam, 0, qi[1], qi[0]] = 1.0
        c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        ci = np.floor(c).astype(int)
        if not (0 <= ci[0] < w and 0 <= ci[1] < h):
            continue
        draw_gaussian(hm[cam, 0], int(ci[0]), int(ci[1]), r)
        off[cam, :, ci[1], ci[0]] = c - ci
        wh[cam, :, ci[1], ci[0]] = (bw, bh)
        mask[cam, 0, ci[1], ci[0]] = 1.0
        d = q - ci
        if np.all(np.isfinite(d)) and np.all(np.abs(d) <= KP_MAX_REACH * np.array([bw, bh]) + 1.0):
            kp[cam, :, ci[1], ci[0]] = d
            kp_mask[cam, 0, ci[1], ci[0]] = 1.0
    hm_ignore[hm > 1e-2] = 0.0
    return {"hm": hm, "off": off, "wh": wh, "reg_mask": mask, "hm_ignore": hm_ignore, "kp": kp, "kp_mask": kp_mask,
            "kp_hm": kp_hm, "kp_off": kp_off, "kp_reg_mask": kp_reg}

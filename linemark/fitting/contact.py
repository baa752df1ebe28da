"""The parked cars' key points refined laterally by their contact shadow in the stitched BEV.

The boundary line's key points come from the vehicle boxes on the fisheye views (:mod:`linemark.fitting.boundary`):
the bottom mid-point of a box, placed on the ground by the fisheye IPM. The network's key points err by
0.2-0.3 m laterally, and a third of that error is a bias per car and camera that filtering over frames does
not remove (``docs/evaluation.md``, session 20). The BEV itself shows where each car meets the ground: the
floor under a parked car is in its contact shadow, and the BEV is exact on the ground plane (the car's body,
above the ground, is projected *beyond* its footprint, away from the camera, so the floor just outside and
just inside the footprint edge are both visible). So, per car beside the ego (``|y|`` > half the ego's width):

1. take the BEV rows within ``contact_rows_m`` of the car's key point along x, and on each row the pixels
   from ``contact_search_m`` inward of the key point to as far outward (away from the ego);
2. the floor's luminance on each row is the mean of the innermost ``contact_ground_m`` of it, leaving out
   the pixels of painted classes (the network's labels: a slot-entrance line runs just in front of the
   cars);
3. the car's footprint edge on that row is the first pixel, outward, where the luminance falls below
   ``contact_ratio`` times the floor's for two pixels in a row (painted pixels never count as dark);
4. a car with such an edge on at least ``contact_min_rows`` of its rows gets the median edge position as
   its lateral coordinate, and the variance ``contact_std_m ** 2`` when that is smaller than its own; the
   others keep their key point.

The ratio is a property of how dark contact shadows are against the floor. The shipped value was measured on
the tuning layouts, not derived from the renderer (see ``docs/fitting.md``). It is a calibration, like the
key points' noise. The step runs only with a key-point noise model (``keypoint_std_m``: the network's key
points) and a BEV image; exact key points (ground truth) are never moved.

Coordinates: cars in ego metres (x forward, y left); the BEV at its :class:`~linemark.geometry.bev.BevSpec`
(``u = ego_u - y / m_per_px``, ``v = ego_v - x / m_per_px``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.geometry.bev import BevSpec
from linemark.landmarks import MaskClass

_LUMA = np.array([0.299, 0.587, 0.114], np.float32)     # Rec. 601 luma of RGB


@dataclass(frozen=True)
class ContactWindows:
    """The BEV around each car beside the ego, as :func:`refine_by_contact` reads it: ``index`` (K,) the cars'
    rows in the input; ``side`` (K,) +1 left / -1 right; ``offsets_m`` (C,) lateral offsets of the columns from
    the key point, outward (away from the ego) positive; ``ratio`` (K, R, C) float32 each pixel's luminance over
    its row's floor, NaN where the pixel is painted (the labels), outside the BEV or its row has no floor;
    ``inside`` (K,) whether every column of the car's window lies inside the BEV."""

    index: np.ndarray
    side: np.ndarray
    offsets_m: np.ndarray
    ratio: np.ndarray
    inside: np.ndarray


def contact_windows(cars_m: np.ndarray, bev_rgb: np.ndarray, labels: np.ndarray, spec: BevSpec, half_width_m: float,
                    cfg: FittingConfig) -> ContactWindows:
    """The :class:`ContactWindows` of the finite cars (K, 2) ego m with ``|y|`` > ``half_width_m``, in the stitched
    BEV ``bev_rgb`` (H, W, 3) uint8 with its class ids ``labels`` (H, W) at ``spec`` (steps 1-2 above)."""
    cars = np.asarray(cars_m, np.float64).reshape(-1, 2)
    h, w = spec.shape
    if bev_rgb.shape[:2] != (h, w) or labels.shape != (h, w):
        raise ValueError(f"BEV {bev_rgb.shape[:2]} / labels {labels.shape} do not match the BEV spec {(h, w)}")
    m = spec.m_per_px
    x, y = cars[:, 0], cars[:, 1]
    k = (np.isfinite(x) & np.isfinite(y) & (np.abs(y) > half_width_m)).nonzero()[0]
    n_out = int(round(cfg.contact_search_m / m))
    offs = np.arange(-n_out, n_out + 1) * m                           # (C,) m, outward from the key point
    n_rows = int(round(cfg.contact_rows_m / m))
    along = np.arange(-n_rows, n_rows + 1) * m                        # (R,) m along x
    side = np.sign(y[k])
    u = np.rint(spec.ego_u - (y[k, None] + side[:, None] * offs) / m).astype(np.intp)     # (K, C)
    v = np.rint(spec.ego_v - (x[k, None] + along) / m).astype(np.intp)                    # (K, R)
    ok_u, ok_v = (u >= 0) & (u < w), (v >= 0) & (v < h)
    flat = np.clip(v, 0, h - 1)[:, :, None] * w + np.clip(u, 0, w - 1)[:, None, :]     # (K, R, C)
    luma = bev_rgb.reshape(-1, 3)[flat] @ _LUMA                                             # (K, R, C) float32
    usable = (labels.reshape(-1)[flat] == int(MaskClass.BACKGROUND)) & ok_v[:, :, None] & ok_u[:, None, :]
    n_ground = max(int(round(cfg.contact_ground_m / m)), 2)
    g_use = usable[:, :, :n_ground]
    g_n = g_use.sum(axis=2)
    floor = (luma[:, :, :n_ground] * g_use).sum(axis=2) / np.maximum(g_n, 1)                 # (K, R)
    row_ok = (g_n >= 2) & (floor > 1.0)
    ratio = np.where(usable & row_ok[:, :, None], luma / np.where(row_ok, floor, 1.0)[:, :, None], np.nan)
    return ContactWindows(k, side, offs, ratio.astype(np.float32), ok_u.all(axis=1))


def refine_by_contact(cars_m: np.ndarray, var_m2: np.ndarray | None, bev_rgb: np.ndarray, labels: np.ndarray,
                      spec: BevSpec, half_width_m: float, cfg: FittingConfig
                      ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Cars (K, 2) ego m with variances (K,) m^2 (or None), the stitched BEV ``bev_rgb`` (H, W, 3) uint8 and the
    class ids ``labels`` (H, W) at ``spec`` -> (the cars with refined y (K, 2), their variances (K,) or None,
    (K,) bool which cars were refined). The inputs are not modified; with ``cfg.contact_ratio`` 0 nothing is."""
    cars = np.asarray(cars_m, np.float64).reshape(-1, 2)
    done = np.zeros(len(cars), bool)
    if cfg.contact_ratio <= 0 or len(cars) == 0:
        return cars, var_m2, done
    win = contact_windows(cars, bev_rgb, labels, spec, half_width_m, cfg)
    if len(win.index) == 0:
        return cars, var_m2, done
    n_ground = max(int(round(cfg.contact_ground_m / spec.m_per_px)), 2)
    with np.errstate(invalid="ignore"):             # (NaN: painted or unknown, never dark)
        dark = win.ratio < cfg.contact_ratio
    dark = dark[:, :, :-1] & dark[:, :, 1:]                                                  # two in a row
    dark[:, :, :n_ground] = False
    found = dark.any(axis=2)                                                                 # (K, R)
    n_found = found.sum(axis=1)
    good = (n_found >= cfg.contact_min_rows * dark.shape[1]) & win.inside
    if not good.any():
        return cars, var_m2, done
    # the median column of each good car's rows with an edge (rows without one sorted last)
    srt = np.sort(np.where(found[good], dark[good].argmax(axis=2), len(win.offsets_m)), axis=1).astype(np.float64)
    n = n_found[good]
    med = 0.5 * (np.take_along_axis(srt, ((n - 1) // 2)[:, None], 1)[:, 0] + np.take_along_axis(srt, (n // 2)[:, None], 1)[:, 0])
    out = cars.copy()
    kk = win.index[good]
    out[kk, 1] = cars[kk, 1] + win.side[good] * (med * spec.m_per_px + win.offsets_m[0])
    done[kk] = True
    if var_m2 is None:
        return out, None, done
    var = np.asarray(var_m2, np.float64).copy()
    var[kk] = np.minimum(var[kk], cfg.contact_std_m ** 2)
    return out, var, done

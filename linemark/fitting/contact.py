"""The parked cars' key points refined laterally by their contact shadow in the stitched BEV.

The boundary line's key points come from the vehicle boxes on the fisheye views (:mod:`linemark.fitting.boundary`):
each box's ground-contact key point (the network's ``contact`` head), placed on the ground by the fisheye IPM. The network's key points err by
0.2-0.3 m laterally, and a third of that error is a bias per car and camera that filtering over frames does
not remove (``docs/evaluation.md``, session 20). The BEV itself shows where each car meets the ground: the
floor under a parked car is in its contact shadow, and the BEV is exact on the ground plane (the car's body,
above the ground, is projected *beyond* its footprint, away from the camera, so the floor just outside and
just inside the footprint edge are both visible). So, per car beside the ego (``|y|`` > half the ego's width):

1. take the BEV rows within ``contact_rows_m`` of the car's key point along x, and on each row the pixels
   from ``contact_search_m`` inward of the key point to as far outward (away from the ego); only for the cars
   the boundary rule could put in a row in this frame (:func:`boundary_candidates`);
2. the floor's luminance on each row is the mean of the innermost ``contact_ground_m`` of it, leaving out
   the pixels of painted classes (the network's labels: a slot-entrance line runs just in front of the
   cars);
3. the car's footprint edge on that row is the first pixel, outward, where the luminance falls below
   ``contact_ratio`` times the floor's for two pixels in a row (painted pixels never count as dark);
4. a car with such an edge on at least ``contact_min_rows`` of its rows gets the median edge position as
   its lateral coordinate, and the variance ``contact_std_m ** 2`` when that is smaller than its own; the
   others keep their key point;
5. in an angled row (the slot dividers on the car's side lean more than ``contact_angled_lean_deg`` from the
   aisle's normal: :func:`row_lean_deg` of the labels, against the frame's fitted aisle angle) a refined car is
   put ``contact_angled_outward_m`` further out. There the car's facing edge is slanted, so the edge read at
   the key point's x is the edge's middle only if that x is; the network places its key points towards the
   nearer corner, and the refined points land 0.2 m inward of the middle (the point the boundary line runs
   through; from the true key points only 0.06-0.09 m). The shift is that measured median, a calibration of
   the perception's key points like their noise model, kept in the network's sidecar
   (``python -m linemark.eval.contact ... --perception net --write-sidecar`` measures it);
6. with ``contact_max_shift_m`` (None by default: no limit) a car whose edge, after step 5, lies farther than
   that from its key point is left as it was (not moved, its variance kept): the edge and the key point disagree
   by more than the refined key points' own error (session 34: measured, not shipped, ``docs/evaluation.md``);
7. a car with a key point the key-point refiner placed (``fixed``: a finite refiner spread) is not moved by an
   edge unless ``contact_refined``: the refined key points are better than the edge read from them (session 36,
   ``docs/evaluation.md``). In an angled row (as step 5) it is put ``contact_refined_outward_m`` further out instead,
   its variance kept: the refiner's own inward bias on slanted edges, kept in the refiner's sidecar.

The ratio is a property of how dark contact shadows are against the floor. The shipped value was measured on
the tuning layouts, not derived from the renderer (see ``docs/fitting.md``). It is a calibration, like the
key points' noise. The step runs only with a key-point noise model (``keypoint_std_m``: the network's key
points) and a BEV image; exact key points (ground truth) are never moved.

Coordinates: cars in ego metres (x forward, y left); the BEV at its :class:`~linemark.geometry.bev.BevSpec`
(``u = ego_u - y / m_per_px``, ``v = ego_v - x / m_per_px``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.geometry.bev import BevSpec
from linemark.landmarks import MaskClass


@dataclass(frozen=True)
class ContactWindows:
    """The BEV around each car beside the ego, as :func:`refine_by_contact` reads it: ``index`` (K,) the cars'
    rows in the input; ``side`` (K,) +1 left / -1 right; ``offsets_m`` (C,) lateral offsets of the columns from
    the key point, outward (away from the ego) positive; ``luma`` (K, R, C) uint8 the BEV's luminance (Rec. 601,
    OpenCV's gray) on the car's R rows and C columns; ``usable`` (K, R, C) bool: inside the BEV and not painted (the
    labels); ``floor`` (K, R) float64 each row's floor luminance, 0 where the row has none (fewer than two usable
    pixels in its innermost ``contact_ground_m``); ``inside`` (K,) whether every column lies inside the BEV;
    ``ground_cols`` the number of those innermost columns the floor is read from."""

    index: np.ndarray
    side: np.ndarray
    offsets_m: np.ndarray
    luma: np.ndarray
    usable: np.ndarray
    floor: np.ndarray
    inside: np.ndarray
    ground_cols: int

    def ratio(self) -> np.ndarray:
        """(K, R, C) float32 each pixel's luminance over its row's floor; NaN where unusable or without a floor."""
        ok = self.usable & (self.floor > 0)[:, :, None]
        return np.where(ok, self.luma / np.where(self.floor > 0, self.floor, 1.0)[:, :, None], np.nan).astype(np.float32)

    def darker_than(self, ratio: float) -> np.ndarray:
        """(K, R, C) bool: usable pixels whose luminance is below ``ratio`` times their row's floor (none on a row
        without a floor). The luminance is an integer, so ``luma < ratio * floor`` is ``luma < ceil(ratio * floor)``:
        one comparison of uint8 arrays."""
        thr = np.ceil(ratio * self.floor).astype(np.uint8)                # (ratio < 1: at most 254)
        return (self.luma < thr[:, :, None]) & self.usable


def contact_windows(cars_m: np.ndarray, bev_rgb: np.ndarray, labels: np.ndarray, spec: BevSpec, half_width_m: float,
                    cfg: FittingConfig) -> ContactWindows:
    """The :class:`ContactWindows` of the finite cars (K, 2) ego m with ``|y|`` > ``half_width_m``, in the stitched
    BEV ``bev_rgb`` (H, W, 3) uint8 with its class ids ``labels`` (H, W) at ``spec`` (steps 1-2 above).
    The pixels are gathered with one nearest-neighbour ``cv2.remap`` of each image at integer coordinates
    (exactly those pixels; outside the BEV: label 255, never usable) and the luminance is OpenCV's RGB -> gray."""
    cars = np.asarray(cars_m, np.float64).reshape(-1, 2)
    h, w = spec.shape
    if bev_rgb.shape[:2] != (h, w) or labels.shape != (h, w):
        raise ValueError(f"BEV {bev_rgb.shape[:2]} / labels {labels.shape} do not match the BEV spec {(h, w)}")
    m = spec.m_per_px
    x, y = cars[:, 0], cars[:, 1]
    k = (np.isfinite(x) & np.isfinite(y) & (np.abs(y) > half_width_m)).nonzero()[0]
    n_out = int(round(cfg.contact_search_m / m))
    n_c = 2 * n_out + 1
    offs = np.arange(-n_out, n_out + 1) * m                           # (C,) m, outward from the key point
    n_rows = int(round(cfg.contact_rows_m / m))
    n_r, n_k = 2 * n_rows + 1, len(k)
    side = np.sign(y[k])
    # columns: u = ego_u - (y + side * offset) / m; rows: v = ego_v - (x + along) / m (pixel centres: rounded)
    u = np.rint((spec.ego_u - y[k] / m)[:, None] - side[:, None] * np.arange(-n_out, n_out + 1)).astype(np.float32)
    v = np.rint((spec.ego_v - x[k] / m)[:, None] - np.arange(-n_rows, n_rows + 1)).astype(np.float32)
    if n_k == 0:
        z = np.zeros((0, n_r, n_c), np.uint8)
        return ContactWindows(k, side, offs, z, z.astype(bool), np.zeros((0, n_r)), np.zeros(0, bool),
                              _ground_cols(cfg, m))
    map_u = np.repeat(u, n_r, axis=0)                                  # (K R, C): row r of car k is k * R + r
    map_v = np.repeat(v.reshape(-1, 1), n_c, axis=1)
    rgb = cv2.remap(bev_rgb, map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    luma = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    usable = cv2.remap(labels, map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=255) == int(MaskClass.BACKGROUND)
    n_ground = _ground_cols(cfg, m)
    g_use = usable[:, :n_ground]
    g_n = g_use.sum(axis=1)
    floor = (luma[:, :n_ground] * g_use).sum(axis=1, dtype=np.int32) / np.maximum(g_n, 1)   # (K R,)
    floor = np.where((g_n >= 2) & (floor > 1.0), floor, 0.0)
    inside = (u.min(axis=1) >= 0) & (u.max(axis=1) <= w - 1)
    return ContactWindows(k, side, offs, luma.reshape(n_k, n_r, n_c), usable.reshape(n_k, n_r, n_c),
                          floor.reshape(n_k, n_r), inside, n_ground)


def _ground_cols(cfg: FittingConfig, m_per_px: float) -> int:
    """Columns of the innermost ``contact_ground_m`` of a window (at least 2)."""
    return max(int(round(cfg.contact_ground_m / m_per_px)), 2)


def boundary_candidates(cars_m: np.ndarray, spec: BevSpec, half_width_m: float, cfg: FittingConfig) -> list[int]:
    """Indices of the cars (K, 2) ego m that the boundary rule (:func:`~linemark.fitting.boundary.boundary_segments`)
    could put in a row in this frame once refined, the only ones worth the BEV's pixels: per side, beside the ego,
    inside the rule's lateral limit and x range, and within ``boundary_lateral_tol_m + 2 boundary_recentre_m +
    2 contact_search_m`` of the side's nearest car (a row reaches that far beyond its nearest car after the two
    re-centring rounds, and refinement moves any car by at most ``contact_search_m``). The row behind
    (back to back, about a car length further out) is left as it is. (Python floats: a frame has a few dozen.)"""
    x_min, x_max, y_min, y_max = spec.extent_m
    lat_max = min(cfg.boundary_max_lateral_m, max(-y_min, y_max)) + cfg.contact_search_m
    pad = cfg.boundary_extent_pad_m
    x_lo, x_hi = x_min - pad, x_max + pad
    sides: dict[bool, list[tuple[int, float]]] = {True: [], False: []}
    for i, (x, y) in enumerate(cars_m.tolist()):
        ay = abs(y)
        if half_width_m < ay <= lat_max and x_lo <= x <= x_hi:       # (False for NaN)
            sides[y > 0].append((i, ay))
    reach = cfg.boundary_lateral_tol_m + 2 * cfg.boundary_recentre_m + 2 * cfg.contact_search_m
    out = []
    for c in sides.values():
        if c:
            lim = min(ay for _, ay in c) + reach
            out.extend(i for i, ay in c if ay <= lim)
    return sorted(out)


LEAN_SCALE = 4              # the parking mask is read at 1 / LEAN_SCALE of the BEV's resolution for the lean
LEAN_MIN_EDGE_PX = 12      # a side needs this many of those pixels on dividers' edges for a lean
LEAN_ROUNDS = 3           # rounds of the split of the edges into the aisle lines' and the dividers'
LEAN_EDGE = 100.0          # an edge pixel: Sobel gradient magnitude above this (of a 0 / 255 mask, area-averaged)


def row_lean_deg(labels: np.ndarray, spec: BevSpec, half_width_m: float,
                 sides: set[float] = frozenset((1.0, -1.0)), aisle_heading_rad: float | None = None) -> dict[float, float]:
    """How far the slot dividers beside the ego lean from the aisle's normal, degrees in [0, 90), per side
    (+1 left, -1 right; NaN: fewer than ``LEAN_MIN_EDGE_PX`` edge pixels of dividers on it): perpendicular and
    parallel rows about 0, the angled rows of the synthetic lots (slots leaning 30 deg) about 25.

    From the class ids ``labels`` (H, W) at ``spec``: the parking class as a 0 / 255 mask, area-averaged to
    1 / ``LEAN_SCALE`` of the resolution, and its Sobel gradients. ``aisle_heading_rad``: the aisle's direction
    in the ego frame (rad from the ego's x axis: the fitted lane / median lines'), None for the ego heading.
    Each side is the band beyond ``half_width_m`` + 0.2 m of the ego's centre, measured across the aisle (so an ego
    turned against its aisle reads each row on its own side). On it the edge pixels (magnitude > ``LEAN_EDGE``)
    are split into the aisle lines' (the slot entrance and end lines) and the dividers': the aisle lines' mean
    orientation (doubled angles, weighted by the squared magnitude) starts from the aisle's normal, and for
    ``LEAN_ROUNDS`` rounds the edges within 45 deg of it are the aisle lines'; the rest are the dividers', and
    the lean is their mean orientation against the aisle lines' normal."""
    h, w = spec.shape
    out = {s: float("nan") for s in sides}
    if not sides:
        return out
    # every second pixel (paint is >= 0.1 m wide: 3 px), then area-averaged to 1 / LEAN_SCALE
    mask = cv2.compare(labels[::2, ::2], int(MaskClass.PARKING), cv2.CMP_EQ)
    small = cv2.resize(mask, (w // LEAN_SCALE, h // LEAN_SCALE), interpolation=cv2.INTER_AREA)
    gu, gv = cv2.spatialGradient(small)                              # int16: the exact 3x3 Sobel of uint8
    k = np.flatnonzero(cv2.magnitude(gu.astype(np.float32), gv.astype(np.float32)) > LEAN_EDGE)   # edge pixels
    a, b = gu.ravel()[k].astype(np.float64), gv.ravel()[k].astype(np.float64)   # (N,) their gradients
    dbl = np.stack([a * a - b * b, 2.0 * a * b])                     # doubled angles: (g_u + i g_v)^2, (2, N)
    hd = 0.0 if aisle_heading_rad is None or not math.isfinite(aisle_heading_rad) else float(aisle_heading_rad)
    # the aisle lines' normal in the BEV is the gradient direction -hd (u right, v down): doubled, (cos, -sin) of 2 hd
    start = np.array([math.cos(2 * hd), -math.sin(2 * hd)])
    # each edge pixel's offset across the aisle from the ego's centre, + to the left: -x sin hd + y cos hd (pixel
    # (c, r) of the small mask holds the full-resolution samples 4c, 4c + 2 and rows alike: centre 4c + 1)
    cols, rows = k % small.shape[1], k // small.shape[1]
    x = (spec.ego_v - (LEAN_SCALE * rows + 1.0)) * spec.m_per_px
    y = (spec.ego_u - (LEAN_SCALE * cols + 1.0)) * spec.m_per_px
    across = y * math.cos(hd) - x * math.sin(hd)
    reach = half_width_m + 0.2
    for s in sides:
        e = dbl[:, s * across > reach]
        za = start
        for _ in range(LEAN_ROUNDS):
            za = e @ (za @ e > 0)                               # (2,) the aisle lines' doubled orientation
        div = za @ e <= 0
        if np.count_nonzero(div) < LEAN_MIN_EDGE_PX:
            continue
        zd = e @ div
        # a divider of a perpendicular row has its gradient along the aisle lines: doubled, opposite theirs
        out[s] = abs(math.degrees(math.atan2(-(zd[1] * za[0] - zd[0] * za[1]), -(zd[0] * za[0] + zd[1] * za[1])) / 2))
    return out


def moves_any(cfg: FittingConfig, fixed: np.ndarray | None) -> bool:
    """Whether :func:`refine_by_contact` with ``cfg`` can move a car when ``fixed`` (K,) bool of them are the
    refiner's: the step is on (``contact_ratio`` > 0) and some car is not fixed, or the fixed ones are moved too
    (``contact_refined``), or they take their angled-row shift (``contact_refined_outward_m`` > 0). The pipeline
    skips the step (and the painted lines it needs first) otherwise."""
    if cfg.contact_ratio <= 0:
        return False
    if fixed is None or cfg.contact_refined or (cfg.contact_refined_outward_m or 0.0) > 0:
        return True
    return not np.asarray(fixed, bool).all()


def refine_by_contact(cars_m: np.ndarray, var_m2: np.ndarray | None, bev_rgb: np.ndarray, labels: np.ndarray,
                      spec: BevSpec, half_width_m: float, cfg: FittingConfig, aisle_heading_rad: float | None = None,
                      fixed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Cars (K, 2) ego m with variances (K,) m^2 (or None), the stitched BEV ``bev_rgb`` (H, W, 3) uint8 and the
    class ids ``labels`` (H, W) at ``spec`` -> (the cars with refined y (K, 2), their variances (K,) or None,
    (K,) bool which cars were refined). ``aisle_heading_rad``: the frame's aisle angle in the ego frame (the
    fitted lane / median lines', :func:`~linemark.fitting.fit.painted_aisle_heading`) for the rows' lean (step
    5), None for the ego heading. ``fixed`` (K,) bool: cars never moved (the refiner's, unless
    ``cfg.contact_refined``); they still count for which cars are candidates. The inputs are not modified; with
    ``cfg.contact_ratio`` 0 nothing is."""
    cars = np.asarray(cars_m, np.float64).reshape(-1, 2)
    done = np.zeros(len(cars), bool)
    if cfg.contact_ratio <= 0 or len(cars) == 0:
        return cars, var_m2, done
    cand = boundary_candidates(cars, spec, half_width_m, cfg)
    held: list[int] = []            # the refiner's cars among them, beside the ego: not moved by an edge (step 7)
    if fixed is not None and not cfg.contact_refined:
        free = ~np.asarray(fixed, bool).reshape(len(cars))
        held = [k for k in cand if not free[k] and abs(cars[k, 1]) > half_width_m]
        cand = [k for k in cand if free[k]]
    shift_held = cfg.contact_refined_outward_m or 0.0
    if not held or shift_held <= 0:
        held = []
    if not cand and not held:
        return cars, var_m2, done
    out = cars.copy()
    var = None if var_m2 is None else np.asarray(var_m2, np.float64).copy()
    lean: dict[float, float] = {}

    def leans(sides: set[float]) -> dict[float, float]:
        # the rows' lean per side (row_lean_deg), read once per frame for the sides asked so far
        missing = {s for s in sides if s not in lean}
        if missing:
            lean.update(row_lean_deg(labels, spec, half_width_m, sides=missing, aisle_heading_rad=aisle_heading_rad))
        return lean

    if cand:
        cand_a = np.asarray(cand)
        win = contact_windows(cars[cand_a], bev_rgb, labels, spec, half_width_m, cfg)     # (every candidate is beside)
        n_ground = win.ground_cols
        dark = win.darker_than(cfg.contact_ratio)
        dark = dark[:, :, n_ground:-1] & dark[:, :, n_ground + 1:]             # two in a row, beyond the floor's columns
        found = dark.any(axis=2)                                                                 # (K, R)
        n_found = found.sum(axis=1)
        good = (n_found >= cfg.contact_min_rows * dark.shape[1]) & win.inside
        if good.any():
            # the median column of each good car's rows with an edge (rows without one sorted last)
            srt = np.sort(np.where(found[good], dark[good].argmax(axis=2) + n_ground, len(win.offsets_m)), axis=1)
            n = n_found[good]
            rows = np.arange(len(n))
            med = 0.5 * (srt[rows, (n - 1) // 2] + srt[rows, n // 2])
            kk = cand_a[win.index[good]]
            shift = med * spec.m_per_px + win.offsets_m[0]
            if cfg.contact_angled_outward_m:
                # cars in angled rows: their edge read outward by the calibration (step 5 of the module doc)
                lv = leans(set(win.side[good].tolist()))
                shift = shift + np.array([cfg.contact_angled_outward_m if lv[s] > cfg.contact_angled_lean_deg else 0.0
                                          for s in win.side[good].tolist()])
            if cfg.contact_max_shift_m is not None:
                near = np.abs(shift) <= cfg.contact_max_shift_m                  # step 6: an edge far from the key point
                kk, shift, side = kk[near], shift[near], win.side[good][near]
            else:
                side = win.side[good]
            out[kk, 1] = cars[kk, 1] + side * shift
            done[kk] = True
            if var is not None:
                var[kk] = np.minimum(var[kk], cfg.contact_std_m ** 2)
    if held:
        # step 7: the refiner's cars in angled rows, put outward by its own calibration (their variance kept)
        sides = [1.0 if cars[k, 1] > 0 else -1.0 for k in held]
        lv = leans(set(sides))
        for k, s in zip(held, sides, strict=True):
            if lv[s] > cfg.contact_angled_lean_deg:
                out[k, 1] = cars[k, 1] + s * shift_held
                done[k] = True
    return out, var, done

"""Longitudinal parking lines (paper §3.2.3, after Algorithm 1).

The parking mask holds the longitudinal lines (along the slot entrances / slot ends) and the slot
dividers across them. Horizontal scan lines would cut the dividers too, so, as the paper does:

1. rotate the mask by the rotation angle of the lane/median lines (the aisle direction; the ego
   heading when none was found) so that the longitudinal lines run vertically;
2. traverse it longitudinally: keep only vertical runs of at least ``parking_min_run_m`` (a morphological
   opening with a vertical 1 x L kernel), which removes the dividers whatever their number;
3. group the kept pixels into lines by column (gaps > ``parking_group_gap_px`` split);
4. rotate each group's points back and fit the line by least squares.

The angle is refined once from the fitted lines themselves when it was off by more than 1 degree.
"""

from __future__ import annotations

import cv2
import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine, fit_u_of_v
from linemark.fitting.oriented import rotation_to_vertical
from linemark.landmarks import LandmarkType


def _axis_angle_of_heading(heading_rad: float) -> float:
    """Ego heading of a line -> its direction angle in BEV (u, v) from +u, in [0, pi)."""
    # ego direction (cos h, sin h) -> BEV (du, dv) = (-sin h, -cos h)
    return float(np.mod(np.arctan2(-np.cos(heading_rad), -np.sin(heading_rad)), np.pi))


def longitudinal_runs(mask: np.ndarray, axis_angle: float, min_run_px: int, row_step: int = 1
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotate ``mask`` (H, W) bool so ``axis_angle`` is vertical and keep vertical runs >= ``min_run_px``.
    Returns (kept rotated mask, R, o) with rotated points ``p' = R p + o``; the kept mask holds every
    ``row_step``-th row of the rotated mask (row k of it is rotated row ``k * row_step``). Only the
    bounding box of the mask is rotated (speed); within 4 degrees of vertical it is not rotated at all:
    a line of width w tilted by d has vertical runs of w / sin(d), still longer than ``min_run_px``."""
    vs = np.nonzero(mask.any(axis=1))[0]
    us = np.nonzero(mask.any(axis=0))[0]
    v0, v1, u0, u1 = vs[0], vs[-1] + 1, us[0], us[-1] + 1
    crop = mask[v0:v1, u0:u1].view(np.uint8)
    shift = np.array([u0, v0], np.float64)
    if abs((np.pi / 2 - axis_angle + np.pi / 2) % np.pi - np.pi / 2) < np.deg2rad(0.5):
        R, o, rot = np.eye(2), -shift, crop
    else:
        R, oc, size = rotation_to_vertical(axis_angle, crop.shape)
        o = oc - R @ shift
        rot = cv2.warpAffine(crop, np.hstack([R, oc[:, None]]), size, flags=cv2.INTER_NEAREST)
    kernel = np.ones((max(int(np.ceil(min_run_px / row_step)), 1), 1), np.uint8)
    return cv2.morphologyEx(np.ascontiguousarray(rot[::row_step]), cv2.MORPH_OPEN, kernel) > 0, R, o


def _fit_groups(kept: np.ndarray, R: np.ndarray, o: np.ndarray, cfg: FittingConfig, row_step: int) -> list[FittedLine]:
    cols = np.nonzero(kept.any(axis=0))[0]
    if len(cols) == 0:
        return []
    splits = np.nonzero(np.diff(cols) > cfg.parking_group_gap_px)[0] + 1
    lines = []
    for group in np.split(cols, splits):
        sub = kept[:, group[0]: group[-1] + 1]
        vs, us = np.nonzero(sub)
        if len(vs) < 2:
            continue
        vs = vs * row_step
        us = us + group[0]
        if vs.max() - vs.min() < 1:
            continue
        a, c = fit_u_of_v(us.astype(np.float64), vs.astype(np.float64))
        # rotated frame: line u' = a v' + c, direction (a, 1) -> pointing to smaller v' is (-a, -1)
        d_rot = np.array([-a, -1.0]) / np.hypot(a, 1.0)
        v_mid = (vs.min() + vs.max()) / 2.0
        p_rot = np.array([a * v_mid + c, v_mid])
        t = (np.stack([us, vs], axis=1) - p_rot) @ d_rot
        p = R.T @ (p_rot - o)
        d = R.T @ d_rot
        lines.append(FittedLine(LandmarkType.PARKING, p, d, float(t.min()), float(t.max()), int(len(vs))))
    return lines


def fit_parking(mask: np.ndarray, cfg: FittingConfig, m_per_px: float,
                heading_rad: float = 0.0) -> list[FittedLine]:
    """Longitudinal parking lines of the parking mask (H, W) bool; ``heading_rad`` is the ego-frame
    angle of the aisle (from the lane/median fit, else 0 = the ego heading)."""
    if not mask.any():
        return []
    min_run = int(round(cfg.parking_min_run_m / m_per_px))
    angle = _axis_angle_of_heading(heading_rad)
    lines: list[FittedLine] = []
    step = max(cfg.scan_interval_px // 2, 1)
    for _ in range(2):
        kept, R, o = longitudinal_runs(mask, angle, min_run, step)
        lines = _fit_groups(kept, R, o, cfg, step)
        if not lines:
            return []
        w = np.array([ln.n_points for ln in lines], np.float64)
        z = np.sum(w * np.exp(2j * np.array([np.arctan2(ln.direction_px[1], ln.direction_px[0]) for ln in lines])))
        refined = float(np.mod(np.angle(z) / 2, np.pi))
        diff = abs((refined - angle + np.pi / 2) % np.pi - np.pi / 2)
        if diff <= np.deg2rad(1.0) or diff > np.deg2rad(15.0):
            break
        angle = refined
    return lines

"""Inverse perspective mapping (IPM): camera pixels <-> points on the ground plane (ego z = 0).

Works for every camera model in :mod:`linemark.geometry.camera`, because it only uses the model's
``unproject`` (pixel -> unit ray) and ``project`` (camera point -> pixel):

    pixel --unproject--> ray d_cam --R_ego_cam--> d_ego;   P = o + s d_ego with s = -o_z / d_z

where ``o`` is the camera centre in ego. The ray hits the ground "ahead" only if it points down
(d_z < 0) and the hit lies in front of the camera (s > 0); otherwise the result is NaN.
Later stages use this to place vehicle key points and line end points on the ground.
"""

from __future__ import annotations

import numpy as np

from linemark.geometry.rig import RigCamera

# Rays flatter than this (|d_z|, i.e. sin of the depression angle) are treated as missing the
# ground: their hit point would be hundreds of metres away and numerically meaningless.
MIN_DEPRESSION_SIN = 1e-6


def pixel_to_ground(rig_camera: RigCamera, pixels: np.ndarray) -> np.ndarray:
    """(N, 2) pixels (u, v) of ``rig_camera`` -> (N, 3) ego points (x, y, 0) in metres.

    NaN rows where the pixel is outside the model's field of view or its ray does not hit the
    ground in front of the camera (at or above the horizon).
    """
    px = np.asarray(pixels, dtype=np.float64)
    if px.ndim != 2 or px.shape[1] != 2:
        raise ValueError(f"pixels must have shape (N, 2), got {px.shape}")
    origin, d = rig_camera.rays_in_ego(px)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = -origin[2] / d[:, 2]
        ok = np.isfinite(s) & (d[:, 2] < -MIN_DEPRESSION_SIN) & (s > 0)
    pts = origin[None, :] + s[:, None] * d
    pts[:, 2] = 0.0
    pts[~ok] = np.nan
    return pts


def ground_to_pixel(rig_camera: RigCamera, points_in_ego: np.ndarray) -> np.ndarray:
    """(N, 3) ego points (or (N, 2) ground points x, y with z = 0) -> (N, 2) pixels.

    NaN rows where the point is outside the camera's field of view. Pixels may lie outside the
    image rectangle; test with :func:`linemark.geometry.camera.in_image`.
    """
    p = np.asarray(points_in_ego, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points_in_ego must have shape (N, 3) or (N, 2), got {p.shape}")
    if p.shape[1] == 2:
        p = np.concatenate([p, np.zeros((p.shape[0], 1))], axis=1)
    T = rig_camera.T_cam_ego
    # einsum, not matmul: an (N, 3) @ (3, 3) product goes to multi-threaded BLAS, which is several
    # times slower on a small, busy machine (this runs on every BEV pixel when a Stitcher is built)
    points_in_cam = np.einsum("ij,nj->ni", T[:3, :3], p) + T[:3, 3]
    return rig_camera.model.project(points_in_cam)

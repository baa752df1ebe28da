"""Which painted ground the stitched BEV actually shows: paint behind a parked car is not visible.

A BEV pixel is sampled from the camera that dominates it in the stitch (:class:`~linemark.geometry.stitch.Stitcher`'s
blend weights); where that camera's ray to the ground point passes through a car's 3D box first, the stitched
BEV shows the car (smeared over the ground), not the paint. The network's training labels mark such paint
as ignore (:mod:`linemark.net.cache`), and the pipeline's scoring leaves it out of a line's visible length
(:mod:`linemark.eval.report`), so both measure what the BEV image holds.
"""

from __future__ import annotations

import numpy as np

from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, Rig


def hidden_by_vehicles(ground_xy: np.ndarray, cam_xyz: np.ndarray, vehicles) -> np.ndarray:
    """(N,) bool: the segment from camera centre ``cam_xyz`` (N, 3) to ground point ``ground_xy`` (N, 2)
    (z = 0) passes through one of ``vehicles`` (:class:`~linemark.data.ground_truth.GtVehicle` boxes),
    i.e. that ground point shows the vehicle in the stitched BEV, not the paint (slab test per box)."""
    n = len(ground_xy)
    hidden = np.zeros(n, bool)
    if n == 0:
        return hidden
    g = np.concatenate([ground_xy, np.zeros((n, 1))], 1)
    for v in vehicles:
        c, s = np.cos(v.yaw_rad), np.sin(v.yaw_rad)
        R = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])      # ego -> box axes
        o = (cam_xyz - v.center_m) @ R.T
        d = (g - v.center_m) @ R.T - o
        half = v.size_m / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t0, t1 = (-half - o) / d, (half - o) / d
        lo = np.nanmax(np.minimum(t0, t1), axis=1)
        hi = np.nanmin(np.maximum(t0, t1), axis=1)
        hidden |= (hi >= np.maximum(lo, 0.0)) & (lo <= 0.999)
    return hidden


class PaintVisibility:
    """Marks the painted BEV pixels that the stitched BEV of ``rig`` shows covered by a vehicle.

    Args:
        rig: the sequence's rig (camera centres, and the stitch's dominant camera per pixel).
        spec: the BEV the masks are drawn on.
        stitcher: an existing ``Stitcher(rig, spec)`` to take the blend weights from (building one takes
            about 0.3 s at 600x480); default: a new one.
    """

    def __init__(self, rig: Rig, spec: BevSpec, stitcher=None) -> None:
        if stitcher is None:
            from linemark.geometry.stitch import Stitcher

            stitcher = Stitcher(rig, spec)
        if stitcher.weights.shape[1:] != spec.shape:
            raise ValueError(f"PaintVisibility: the stitcher's BEV is {stitcher.weights.shape[1:]}, the spec's {spec.shape}")
        self.spec = spec
        self.dominant = stitcher.weights.argmax(0)          # (H, W) camera index per pixel
        self.cam_xyz = np.stack([rig[c].T_ego_cam[:3, 3] for c in CAMERA_ORDER])

    def hidden(self, mask: np.ndarray, vehicles) -> np.ndarray:
        """(H, W) bool: painted pixels (``mask`` > 0, 255 excluded) of ``mask`` (H, W) hidden by ``vehicles``."""
        out = np.zeros(mask.shape, bool)
        vv, uu = np.nonzero((mask > 0) & (mask != 255))
        if len(vv) and len(vehicles):
            ground = self.spec.bev_px_to_ego(np.stack([uu, vv], 1).astype(np.float64))[:, :2]
            out[vv, uu] = hidden_by_vehicles(ground, self.cam_xyz[self.dominant[vv, uu]], vehicles)
        return out

    def visible_mask(self, mask: np.ndarray, vehicles) -> np.ndarray:
        """``mask`` (H, W) with its hidden paint set to background (0)."""
        hid = self.hidden(mask, vehicles)
        if not hid.any():
            return mask
        out = mask.copy()
        out[hid] = 0
        return out

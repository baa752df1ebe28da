"""The bird's-eye-view (BEV) image frame (paper §3.2.1).

BEV pixel frame: (u, v) = (column, row), integer values at pixel centres. Row 0 is the front edge
(ego +x points up in the image), column 0 the left edge (ego +y points left). The ego origin sits
at pixel ``(ego_u, ego_v)`` (default: the image centre). So

    u = ego_u - y_ego / m_per_px,        v = ego_v - x_ego / m_per_px.

Default: 600 x 480 px (H x W) at 0.03 m/px, i.e. 18 m along the car and 14.4 m across, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linemark.errors import ConfigError
from linemark.geometry.rig import EgoFootprint


@dataclass(frozen=True)
class BevSpec:
    """Size (``height_px`` x ``width_px``), scale (``m_per_px``) and ego position of the BEV image."""

    height_px: int = 600
    width_px: int = 480
    m_per_px: float = 0.03
    ego_u: float | None = None
    ego_v: float | None = None

    def __post_init__(self) -> None:
        if self.height_px <= 0 or self.width_px <= 0:
            raise ConfigError(f"BEV size must be positive, got {self.width_px}x{self.height_px}")
        if not (np.isfinite(self.m_per_px) and self.m_per_px > 0):
            raise ConfigError(f"BEV metres per pixel must be positive, got {self.m_per_px}")
        if self.ego_u is None:
            object.__setattr__(self, "ego_u", (self.width_px - 1) / 2.0)
        if self.ego_v is None:
            object.__setattr__(self, "ego_v", (self.height_px - 1) / 2.0)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) for numpy arrays."""
        return (self.height_px, self.width_px)

    @property
    def size_wh(self) -> tuple[int, int]:
        return (self.width_px, self.height_px)

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the BEV image edges in ego metres."""
        m = self.m_per_px
        return (
            (self.ego_v - self.height_px + 0.5) * m,
            (self.ego_v + 0.5) * m,
            (self.ego_u - self.width_px + 0.5) * m,
            (self.ego_u + 0.5) * m,
        )

    def ego_to_bev_px(self, points_in_ego_m: np.ndarray) -> np.ndarray:
        """(N, 2|3) ego metres (x, y[, z ignored]) -> (N, 2) BEV pixels (u, v)."""
        p = np.asarray(points_in_ego_m, dtype=np.float64)
        return np.stack([self.ego_u - p[..., 1] / self.m_per_px, self.ego_v - p[..., 0] / self.m_per_px], axis=-1)

    def bev_px_to_ego(self, bev_px: np.ndarray) -> np.ndarray:
        """(N, 2) BEV pixels (u, v) -> (N, 3) ego ground points (x, y, 0) in metres."""
        q = np.asarray(bev_px, dtype=np.float64)
        x = (self.ego_v - q[..., 1]) * self.m_per_px
        y = (self.ego_u - q[..., 0]) * self.m_per_px
        return np.stack([x, y, np.zeros_like(x)], axis=-1)

    def pixel_grid_ego(self) -> np.ndarray:
        """(H, W, 3) ego ground points of every BEV pixel centre."""
        v, u = np.mgrid[0 : self.height_px, 0 : self.width_px].astype(np.float64)
        return self.bev_px_to_ego(np.stack([u, v], axis=-1))

    def footprint_mask(self, footprint: EgoFootprint, margin_m: float = 0.0) -> np.ndarray:
        """(H, W) bool mask of the pixels covered by the ego car."""
        return footprint.contains(self.pixel_grid_ego(), margin_m)

    def scaled_to(self, height_px: int, width_px: int) -> BevSpec:
        """Same ground extent at another resolution (used for network inputs)."""
        s = self.width_px / width_px
        return BevSpec(height_px, width_px, self.m_per_px * s,
                       ego_u=(self.ego_u + 0.5) / s - 0.5, ego_v=(self.ego_v + 0.5) / s - 0.5)

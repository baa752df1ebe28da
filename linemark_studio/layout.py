"""Where the studio puts its images in the viser scene, and the mapping scene point <-> image pixel.

viser's GUI images have no pointer events, scene images do; so the BEV and the four fisheye views
are scene images laid out on the z = 0 plane ("the board") and viewed by a top-down camera. A
scene image of render size (w, h) centred at (cx, cy) spans x in [cx - w/2, cx + w/2] with pixel
column 0 at the left, and y in [cy - h/2, cy + h/2] with pixel row 0 at the *top* (largest y).

The 3D scene (ego car, lines, vehicles in metres) lives elsewhere in the same world, under the
frame ``/scene3d`` at :data:`SCENE3D_ORIGIN`, so that the board and the 3D view never overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linemark.geometry.rig import CAMERA_ORDER, CameraName

BOARD_UNITS_PER_BEV_PX = 0.01  # scene units per BEV pixel (480 x 600 BEV -> 4.8 x 6.0)
SCENE3D_ORIGIN = (0.0, -60.0, 0.0)
GAP = 0.15


@dataclass(frozen=True)
class Panel:
    """One image on the board: ``name`` (scene node), centre (cx, cy), render size (w, h), pixels (W, H)."""

    name: str
    cx: float
    cy: float
    w: float
    h: float
    px_w: int
    px_h: int

    def pixel_to_world(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixel (u, v) of this image -> (N, 3) scene points on z = 0 (pixel centres at +0.5)."""
        q = np.asarray(uv, np.float64).reshape(-1, 2)
        x = self.cx - self.w / 2 + (q[:, 0] + 0.5) * self.w / self.px_w
        y = self.cy + self.h / 2 - (q[:, 1] + 0.5) * self.h / self.px_h
        return np.stack([x, y, np.zeros_like(x)], axis=1)

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2|3) scene points -> (N, 2) pixel (u, v) of this image (may be outside it)."""
        p = np.asarray(xy, np.float64).reshape(-1, np.shape(xy)[-1])
        u = (p[:, 0] - (self.cx - self.w / 2)) * self.px_w / self.w - 0.5
        v = ((self.cy + self.h / 2) - p[:, 1]) * self.px_h / self.h - 0.5
        return np.stack([u, v], axis=1)

    def contains_pixel(self, uv) -> bool:
        u, v = float(uv[0]), float(uv[1])
        return -0.5 <= u <= self.px_w - 0.5 and -0.5 <= v <= self.px_h - 0.5

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in scene units."""
        return (self.cx - self.w / 2, self.cx + self.w / 2, self.cy - self.h / 2, self.cy + self.h / 2)


@dataclass(frozen=True)
class BoardLayout:
    """The BEV in the middle, front view above, rear below, left and right beside it.

    ``bev_px`` (W, H) of the BEV image; ``fisheye_px`` (W, H) of the *display* fisheye images.
    The fisheye panels keep their own pixel grid (display size), scaled to the BEV's height / 2.5.
    """

    bev: Panel
    fisheye: dict[CameraName, Panel]

    @classmethod
    def make(cls, bev_px: tuple[int, int], fisheye_px: tuple[int, int]) -> BoardLayout:
        s = BOARD_UNITS_PER_BEV_PX
        bw, bh = bev_px[0] * s, bev_px[1] * s
        fh = bh / 2.5
        fw = fh * fisheye_px[0] / fisheye_px[1]
        bev = Panel("/board/bev", 0.0, 0.0, bw, bh, *bev_px)
        pos = {
            CameraName.FRONT: (0.0, bh / 2 + GAP + fh / 2),
            CameraName.REAR: (0.0, -(bh / 2 + GAP + fh / 2)),
            CameraName.LEFT: (-(bw / 2 + GAP + fw / 2), 0.0),
            CameraName.RIGHT: (bw / 2 + GAP + fw / 2, 0.0),
        }
        fish = {c: Panel(f"/board/fisheye_{c.value}", pos[c][0], pos[c][1], fw, fh, *fisheye_px) for c in CAMERA_ORDER}
        return cls(bev, fish)

    def panels(self) -> list[Panel]:
        return [self.bev, *self.fisheye.values()]

    def bounds_center(self, which: str = "board") -> tuple[float, float, float]:
        x0, x1, y0, y1 = self.bounds(which)
        return ((x0 + x1) / 2, (y0 + y1) / 2, 0.0)

    def bounds(self, which: str = "board") -> tuple[float, float, float, float]:
        ps = [self.bev] if which == "bev" else self.panels()
        b = np.array([p.bounds for p in ps])
        return (b[:, 0].min(), b[:, 1].max(), b[:, 2].min(), b[:, 3].max())


def ray_hit_z0(ray_origin, ray_direction) -> np.ndarray | None:
    """The (3,) point where a pointer ray meets the board plane z = 0 (None if parallel/behind)."""
    o = np.asarray(ray_origin, np.float64)
    d = np.asarray(ray_direction, np.float64)
    if abs(d[2]) < 1e-9:
        return None
    t = -o[2] / d[2]
    if t <= 0:
        return None
    return o + t * d


def top_down_camera(bounds: tuple[float, float, float, float], fov_rad: float, aspect: float,
                    margin: float = 1.04) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, look_at, up) of a camera looking straight down on ``bounds`` so that all of it fits.

    ``fov_rad`` is the vertical field of view, ``aspect`` width / height of the canvas.
    """
    x0, x1, y0, y1 = bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half_h = max((y1 - y0) / 2, (x1 - x0) / 2 / max(aspect, 1e-3)) * margin
    dist = half_h / np.tan(fov_rad / 2)
    return np.array([cx, cy, dist]), np.array([cx, cy, 0.0]), np.array([0.0, 1.0, 0.0])


def project_to_screen(point, position, look_at, up, fov_rad: float, aspect: float) -> tuple[float, float]:
    """Screen position (0..1, OpenCV convention: (0, 0) top-left) of a world ``point`` for a pinhole
    camera at ``position`` looking at ``look_at`` with ``up``; what a browser test clicks on."""
    p, c, t, u = (np.asarray(a, np.float64) for a in (point, position, look_at, up))
    f = t - c
    f /= np.linalg.norm(f)
    r = np.cross(f, u)
    r /= np.linalg.norm(r)
    uu = np.cross(r, f)
    d = p - c
    z = d @ f
    x, y = d @ r / z, d @ uu / z
    th = np.tan(fov_rad / 2)
    return (0.5 + x / (2 * th * aspect), 0.5 - y / (2 * th))

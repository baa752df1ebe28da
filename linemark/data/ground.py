"""World rasters sampled by the renderer: the lit ground (concrete + paint) and the ceiling.

The ground raster is a top view of the whole lot at ``GROUND_M_PER_PX`` (2 cm): concrete albedo with
low-frequency tone, grain, tyre marks, stains and cracks, the paint of every stroke/marking/text
(with wear), soft contact shadows under parked cars, multiplied by the light pools of the ceiling
lights. Raster pixel (col, row) centre <-> world (x, y) = origin + (col, row) * m_per_px.
A mip pyramid (2, 4, 8, ... cm) lets far pixels sample a pre-filtered level (no aliasing shimmer).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from linemark.data.world import World

GROUND_M_PER_PX = 0.02
CEILING_M_PER_PX = 0.05
MARGIN_M = 3.0
PAINT_RGB = {"white": (0.86, 0.86, 0.83), "yellow": (0.86, 0.62, 0.10)}


@dataclass(frozen=True)
class Raster:
    """A top-view raster: ``levels[k]`` is (H_k, W_k, 3) uint8 at ``m_per_px * 2**k``; world (x, y)
    of pixel (0, 0)'s centre is ``origin_m``."""

    levels: list[np.ndarray]
    m_per_px: float
    origin_m: tuple[float, float]

    def to_px(self, xy_world: np.ndarray, level: int = 0) -> np.ndarray:
        """(N, 2) world metres -> (N, 2) float32 pixel coordinates of ``level``."""
        s = self.m_per_px * (2 ** level)
        o = np.asarray(self.origin_m, np.float32)
        # level k pixel centres sit at (i + 0.5) 2^k - 0.5 in level-0 pixels
        return ((xy_world - o) / s + (0.5 / 2 ** level - 0.5)).astype(np.float32)


def _pyramid(img: np.ndarray, n: int) -> list[np.ndarray]:
    out = [img]
    for _ in range(n - 1):
        out.append(cv2.pyrDown(out[-1]) if min(out[-1].shape[:2]) > 8 else out[-1])
    return out


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """(H, W) float32 ~N(0, 1)-ish smooth noise with features of about ``cell_px`` pixels."""
    h, w = shape
    sh, sw = max(2, int(h / cell_px) + 2), max(2, int(w / cell_px) + 2)
    small = rng.standard_normal((sh, sw)).astype(np.float32)
    big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return big / max(float(big.std()), 1e-6)


def _world_to_px(pts: np.ndarray, origin: tuple[float, float], m: float) -> np.ndarray:
    return (np.asarray(pts, float) - np.asarray(origin)) / m


def _fill(canvas: np.ndarray, poly_px: np.ndarray, value: float) -> None:
    cv2.fillPoly(canvas, [np.round(poly_px * 16).astype(np.int32)], value, lineType=cv2.LINE_AA, shift=4)


def fill_convex_aa(canvas: np.ndarray, poly_px: np.ndarray, value: float) -> None:
    """Anti-aliased fill of a convex polygon (K, 2) pixel coordinates (integer = pixel centre) into a
    float canvas (max-blend). Coverage = clip(0.5 + signed distance to the nearest edge, 0, 1), so the
    painted mass is centred exactly on the polygon (cv2.fillPoly snaps edges to whole pixels)."""
    h, w = canvas.shape
    u0, v0 = np.maximum(np.floor(poly_px.min(axis=0)).astype(int) - 1, 0)
    u1, v1 = np.minimum(np.ceil(poly_px.max(axis=0)).astype(int) + 1, [w - 1, h - 1])
    if u1 < u0 or v1 < v0:
        return
    vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1].astype(np.float32)
    nxt = np.roll(poly_px, -1, axis=0)
    area = np.sum(poly_px[:, 0] * nxt[:, 1] - nxt[:, 0] * poly_px[:, 1])
    sgn = 1.0 if area > 0 else -1.0
    dist = np.full(uu.shape, np.inf, np.float32)
    for a, b in zip(poly_px, nxt, strict=True):
        e = b - a
        length = float(np.hypot(*e))
        if length < 1e-9:
            continue
        d = sgn * ((e[0]) * (vv - a[1]) - (e[1]) * (uu - a[0])) / length
        np.minimum(dist, d, out=dist)
    alpha = np.clip(dist + 0.5, 0.0, 1.0) * value
    sub = canvas[v0 : v1 + 1, u0 : u1 + 1]
    np.maximum(sub, alpha, out=sub)


def stroke_quad(p0: np.ndarray, p1: np.ndarray, width: float) -> np.ndarray:
    """(4, 2) corners of the painted rectangle of a straight piece p0->p1 (world or ego metres)."""
    d = (p1 - p0) / max(float(np.linalg.norm(p1 - p0)), 1e-12)
    n = np.array([-d[1], d[0]]) * width / 2
    return np.array([p0 - n, p1 - n, p1 + n, p0 + n])


def _paint_layers(world: World, rng: np.random.Generator, shape, origin, m) -> dict[str, np.ndarray]:
    """Per paint colour an alpha layer (H, W) float32 0..1 with wear and gaps applied."""
    layers = {c: np.zeros(shape, np.float32) for c in PAINT_RGB}
    for s in world.strokes:
        layer = layers[s.colour]
        keep = 1.0 - s.wear
        for p0, p1 in _split_gaps(s):
            fill_convex_aa(layer, _world_to_px(stroke_quad(p0, p1, s.width_m), origin, m), keep)
    for mk in world.markings:
        _fill(layers[mk.colour], _world_to_px(mk.polygon_w, origin, m), 0.9 - 0.5 * np.mean([s.wear for s in world.strokes[:1]]))
    for t in world.texts:
        _paint_text(layers[t.colour], t, origin, m)
    return layers


def _split_gaps(s) -> list[tuple[np.ndarray, np.ndarray]]:
    """The stroke's painted pieces with its worn-away ``gaps`` (arc-length intervals) cut out."""
    pieces = s.pieces()
    if not s.gaps:
        return pieces
    pts = np.asarray(s.points_w, float)
    out = []
    for a, b in pieces:
        # arc length of a and b along the polyline (straight strokes: distance from the start)
        sa = float(np.linalg.norm(a - pts[0]))
        sb = float(np.linalg.norm(b - pts[0]))
        cuts = [(max(g0, sa), min(g1, sb)) for g0, g1 in s.gaps if g1 > sa and g0 < sb]
        cur = sa
        d = (b - a) / max(sb - sa, 1e-9)
        for g0, g1 in sorted(cuts):
            if g0 > cur:
                out.append((a + d * (cur - sa), a + d * (g0 - sa)))
            cur = max(cur, g1)
        if sb > cur:
            out.append((a + d * (cur - sa), b))
    return out


def _paint_text(layer: np.ndarray, t, origin, m) -> None:
    scale_px = t.height_m / m
    font = cv2.FONT_HERSHEY_DUPLEX
    fs = scale_px / 22.0
    th = max(1, int(round(scale_px / 7)))
    (tw, tht), base = cv2.getTextSize(t.text, font, fs, th)
    patch8 = np.zeros((tht + base + 2 * th, tw + 2 * th), np.uint8)
    cv2.putText(patch8, t.text, (th, tht + th), font, fs, 217, th, cv2.LINE_AA)
    patch = patch8.astype(np.float32) / 255.0
    # patch -> raster: baseline along yaw, text 'up' (patch -y) along yaw + 90 deg
    c, s = np.cos(t.yaw_rad), np.sin(t.yaw_rad)
    ctr = _world_to_px(np.array(t.center_w), origin, m)
    pc = np.array([patch.shape[1] / 2, patch.shape[0] / 2])
    A = np.array([[c, s], [s, -c]])  # patch (u right, v down) -> raster (x, y)
    M = np.hstack([A, (ctr - A @ pc)[:, None]]).astype(np.float64)
    r = int(np.hypot(*patch.shape)) + 2
    x0, y0 = int(ctr[0]) - r, int(ctr[1]) - r
    if x0 < 0 or y0 < 0 or x0 + 2 * r > layer.shape[1] or y0 + 2 * r > layer.shape[0]:
        return
    M[:, 2] -= [x0, y0]
    warped = cv2.warpAffine(patch, M, (2 * r, 2 * r), flags=cv2.INTER_LINEAR)
    sub = layer[y0 : y0 + 2 * r, x0 : x0 + 2 * r]
    np.maximum(sub, warped, out=sub)


def light_field(world: World, shape, origin, m, lighting: str) -> np.ndarray:
    """(H, W) float32 illumination of the floor: ambient + pools below the lit tubes."""
    coarse = 0.25
    ch, cw = int(shape[0] * m / coarse) + 1, int(shape[1] * m / coarse) + 1
    acc = np.zeros((ch, cw), np.float32)
    amb, gain, sigma = {"day": (0.80, 0.30, 2.6), "dim": (0.50, 0.40, 2.4), "night": (0.10, 1.1, 1.9)}[lighting]
    for li in world.lights:
        if li.on:
            for p in (li.a, li.b):
                u, v = (p[0] - origin[0]) / coarse, (p[1] - origin[1]) / coarse
                if 0 <= u < cw and 0 <= v < ch:
                    acc[int(v), int(u)] += 1.0
    acc = cv2.GaussianBlur(acc, (0, 0), sigma / coarse) * (2 * np.pi * (sigma / coarse) ** 2) / 2
    field = amb + gain * np.clip(acc, 0, 1.6)
    return cv2.resize(field, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def build_ground(world: World, rng: np.random.Generator, lighting: str, levels: int = 6,
                 m_per_px: float = GROUND_M_PER_PX) -> Raster:
    """The lit ground raster of ``world`` (see the module docstring) at ``m_per_px``."""
    m = m_per_px
    origin = (-MARGIN_M, -MARGIN_M)
    w_px = int((world.size_m[0] + 2 * MARGIN_M) / m)
    h_px = int((world.size_m[1] + 2 * MARGIN_M) / m)
    shape = (h_px, w_px)
    tone = 1.0 + 0.07 * _smooth_noise(rng, shape, 3.0 / m) + 0.035 * _smooth_noise(rng, shape, 0.4 / m)
    grain = rng.standard_normal(shape, dtype=np.float32)
    tone += 0.03 * cv2.GaussianBlur(grain, (0, 0), 0.016 / m)
    # tyre marks: darker bands along the lanes, and random stains / cracks
    marks = np.zeros(shape, np.float32)
    for y0, y1 in world.aisles_y:
        for yl in np.linspace(y0 + 0.8, y1 - 0.8, 4):
            yy = int((yl - origin[1]) / m)
            cv2.line(marks, (0, yy), (w_px - 1, yy + int(rng.integers(-20, 20))), 0.5, max(1, int(0.18 / m)))
    for _ in range(int(world.size_m[0] * world.size_m[1] / 25)):
        c = (int(rng.integers(0, w_px)), int(rng.integers(0, h_px)))
        ax = (int(rng.uniform(0.1, 0.7) / m), int(rng.uniform(0.1, 0.5) / m))
        cv2.ellipse(marks, c, ax, float(rng.uniform(0, 180)), 0, 360, float(rng.uniform(0.2, 0.8)), -1)
    for _ in range(int(world.size_m[0] * world.size_m[1] / 120)):
        p = np.array([rng.integers(0, w_px), rng.integers(0, h_px)], float)
        pts = [p]
        for _ in range(int(rng.integers(4, 14))):
            p = p + rng.normal(0, 0.24 / m, 2)
            pts.append(p)
        cv2.polylines(marks, [np.array(pts, np.int32)], False, 0.8, 1)
    marks = cv2.GaussianBlur(marks, (0, 0), 0.04 / m)
    tone *= 1.0 - 0.18 * np.clip(marks, 0, 1) * (1 + 0.5 * _smooth_noise(rng, shape, 1.0 / m))
    # contact shadows under parked cars
    shadow = np.zeros(shape, np.float32)
    for v in world.vehicles:
        if v.parked:
            l, w, _ = v.size_m
            c, s = np.cos(v.yaw_rad), np.sin(v.yaw_rad)
            loc = np.array([[l / 2, w / 2], [l / 2, -w / 2], [-l / 2, -w / 2], [-l / 2, w / 2]]) * 0.98
            pts = loc @ np.array([[c, s], [-s, c]]) + np.asarray(v.center_w)
            _fill(shadow, _world_to_px(pts, origin, m), 1.0)
    shadow = cv2.GaussianBlur(shadow, (0, 0), 0.25 / m)
    tone *= 1.0 - 0.55 * shadow
    floor = np.asarray(world.palette.get("floor", (0.5, 0.5, 0.5)), np.float32)
    if world.palette.get("floor_green"):
        floor = floor * np.array([0.94, 1.03, 0.97], np.float32)
    rgb = tone[..., None] * floor
    wear_tex = np.clip(0.92 + 0.2 * _smooth_noise(rng, shape, 0.15 / m), 0, 1)
    for colour, alpha in _paint_layers(world, rng, shape, origin, m).items():
        a = (alpha * wear_tex * (1.0 - 0.3 * shadow))[..., None]
        rgb = rgb * (1 - a) + np.asarray(PAINT_RGB[colour], np.float32) * tone[..., None] * a
    rgb *= light_field(world, shape, origin, m, lighting)[..., None]
    img = np.clip(rgb * 255.0, 0, 255).astype(np.uint8)
    return Raster(_pyramid(img, levels), m, (origin[0], origin[1]))


def build_ceiling(world: World, rng: np.random.Generator, lighting: str) -> Raster:
    """The ceiling seen from below: concrete slab, beams across x every 8 m, pipes, light tubes."""
    m = CEILING_M_PER_PX
    origin = (-MARGIN_M, -MARGIN_M)
    w_px = int((world.size_m[0] + 2 * MARGIN_M) / m)
    h_px = int((world.size_m[1] + 2 * MARGIN_M) / m)
    amb = {"day": 0.62, "dim": 0.42, "night": 0.12}[lighting]
    tone = amb * (1.0 + 0.06 * _smooth_noise(rng, (h_px, w_px), 2.0 / m))
    for xb in np.arange(4.0, world.size_m[0], 8.0):
        x = int((xb - origin[0]) / m)
        tone[:, max(0, x - 6) : x + 6] *= 0.7
    for y0, y1 in world.aisles_y:
        for yp in (y0 - 0.4, y1 + 0.4):
            y = int((yp - origin[1]) / m)
            tone[max(0, y - 2) : y + 2, :] *= 0.55
    # ducts above the rows (lighter, wide), thin sprinkler pipes across every 3 m
    for r in world.rows:
        yd = int(((r.y_entrance + r.y_back) / 2 - origin[1]) / m)
        x0, x1 = int((r.x_range[0] - origin[0]) / m), int((r.x_range[1] - origin[0]) / m)
        half = int(rng.uniform(0.2, 0.4) / m)
        tone[max(0, yd - half) : yd + half, x0:x1] *= float(rng.uniform(1.1, 1.3))
        tone[max(0, yd - half - 1) : yd - half + 1, x0:x1] *= 0.6
    for xp in np.arange(1.5, world.size_m[0], 3.0):
        x = int((xp - origin[0]) / m)
        tone[:, x : x + 1] *= 0.8
    rgb = np.repeat(tone[..., None], 3, axis=2) * np.array([0.98, 0.99, 1.0], np.float32)
    for li in world.lights:
        a = ((np.asarray(li.a) - origin) / m).astype(int)
        b = ((np.asarray(li.b) - origin) / m).astype(int)
        col = (1.0, 1.0, 1.0) if li.on else (0.35 * amb + 0.1,) * 3
        cv2.line(rgb, tuple(int(v) for v in a), tuple(int(v) for v in b), col, max(2, int(0.12 / m)))
    img = np.clip(rgb * 255.0, 0, 255).astype(np.uint8)
    glow = cv2.GaussianBlur(img, (0, 0), 0.35 / m)
    img = np.maximum(img, (glow.astype(np.float32) * 0.8).astype(np.uint8))
    return Raster(_pyramid(img, 4), m, (origin[0], origin[1]))

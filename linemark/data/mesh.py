"""Solid objects as convex parts made of planar quads, for the fisheye rasteriser in ``render.py``.

A part is a convex polyhedron given by its faces: ``faces`` (F, 4, 3) corners in metres, ordered
counter-clockwise when seen from outside (so the outward normal is (c1 - c0) x (c3 - c0)), and
``albedo`` (F, 3) RGB 0..1. Convexity lets the rasteriser draw a part's front faces in any order;
parts are ordered far to near (painter's algorithm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linemark.data.world import Solid, Vehicle

_HAZARD_YELLOW = (0.80, 0.62, 0.08)
_HAZARD_BLACK = (0.05, 0.05, 0.05)
_GLASS = (0.06, 0.07, 0.09)
_TYRE = (0.035, 0.035, 0.04)
_PLASTIC = (0.10, 0.10, 0.11)


@dataclass(frozen=True)
class Part:
    """One convex part: ``faces`` (F, 4, 3) world metres, ``albedo`` (F, 3), ``object_id`` (0 = scenery)."""

    faces: np.ndarray
    albedo: np.ndarray
    object_id: int = 0
    bias: float = 0.0  # added to the painter's distance (draw later when negative)

    @property
    def centroid(self) -> np.ndarray:
        return self.faces.reshape(-1, 3).mean(axis=0)


def _frustum(x0: float, x1: float, y0: float, y1: float, z0: float,
             tx0: float, tx1: float, ty0: float, ty1: float, z1: float) -> np.ndarray:
    """(6, 4, 3) faces of a frustum: bottom rectangle [x0,x1]x[y0,y1] at z0, top [tx0,tx1]x[ty0,ty1] at z1."""
    b = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0]])
    t = np.array([[tx0, ty0, z1], [tx1, ty0, z1], [tx1, ty1, z1], [tx0, ty1, z1]])
    return np.stack([
        b[[0, 3, 2, 1]],                      # bottom (normal -z)
        t[[0, 1, 2, 3]],                      # top (+z)
        np.stack([b[0], b[1], t[1], t[0]]),   # y0 side (-y)
        np.stack([b[1], b[2], t[2], t[1]]),   # x1 side (+x)
        np.stack([b[2], b[3], t[3], t[2]]),   # y1 side (+y)
        np.stack([b[3], b[0], t[0], t[3]]),   # x0 side (-x)
    ])


def box_faces(size: tuple[float, float, float], z0: float = 0.0) -> np.ndarray:
    """(6, 4, 3) faces of an axis-aligned box centred on the local z axis, from z0 to z0 + size[2]."""
    l, w, h = size
    return _frustum(-l / 2, l / 2, -w / 2, w / 2, z0, -l / 2, l / 2, -w / 2, w / 2, z0 + h)


def _place(faces: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return faces @ R.T + np.array([x, y, 0.0])


def _offset(faces: np.ndarray, dx: float = 0.0, dy: float = 0.0) -> np.ndarray:
    return faces + np.array([dx, dy, 0.0])


def vehicle_parts(v: Vehicle, x: float, y: float, yaw: float, detail: bool = True) -> list[Part]:
    """Body, bumper band, cabin (glass sides, roof), four tyres and lamps of a car at (x, y, yaw).

    ``detail=False`` (small images): body, cabin and two axle blocks only (4 parts instead of 11).
    """
    l, w, h = v.size_m
    col = np.asarray(v.colour, float)
    tid = v.track_id
    hood = {"sedan": 0.55, "hatch": 0.58, "suv": 0.6, "van": 0.5}.get(v.style, 0.55) * h
    clear = 0.16
    parts: list[tuple[np.ndarray, np.ndarray, float]] = []
    front = {"sedan": 0.18, "hatch": 0.2, "suv": 0.22, "van": 0.35}.get(v.style, 0.18) * l
    rear = {"sedan": -0.33, "hatch": -0.46, "suv": -0.46, "van": -0.48}.get(v.style, -0.33) * l
    cab = _frustum(rear, front, -w / 2 + 0.06, w / 2 - 0.06, hood,
                   rear + 0.12 * l * (v.style == "sedan") + 0.12, front - 0.5, -w / 2 + 0.2, w / 2 - 0.2, h)
    cab_alb = np.array([_GLASS, col * 0.95, _GLASS, _GLASS, _GLASS, _GLASS])
    if not detail:
        body = _frustum(-l / 2, l / 2, -w / 2, w / 2, clear, -l / 2 + 0.05, l / 2 - 0.08, -w / 2 + 0.04, w / 2 - 0.04, hood)
        body_alb = np.tile(col, (6, 1))
        body_alb[[3, 5]] = col * 0.6 + np.asarray(_PLASTIC) * 0.4  # darker bumpers
        parts += [(body, body_alb, 0.0), (cab, cab_alb, -0.05)]
        for sx in (1, -1):
            axle = _offset(box_faces((0.66, w + 0.02, 0.66), z0=0.0), sx * (l / 2 - 0.85), 0.0)
            parts.append((axle, np.tile(_TYRE, (6, 1)), 0.0))
        return [Part(_place(f, x, y, yaw), a, tid, bias) for f, a, bias in parts]
    # lower body: bumper band (dark plastic) under the painted body
    band = _frustum(-l / 2, l / 2, -w / 2, w / 2, clear, -l / 2, l / 2, -w / 2, w / 2, clear + 0.2)
    parts.append((band, np.tile(_PLASTIC, (6, 1)), 0.0))
    body = _frustum(-l / 2, l / 2, -w / 2, w / 2, clear + 0.2, -l / 2 + 0.05, l / 2 - 0.08, -w / 2 + 0.04, w / 2 - 0.04, hood)
    parts.append((body, np.tile(col, (6, 1)), 0.0))
    parts.append((cab, cab_alb, -0.05))
    # tyres (slightly proud of the body so the side view shows them)
    r = 0.33
    for sx in (1, -1):
        for sy in (1, -1):
            t = _offset(box_faces((2 * r, 0.22, 2 * r), z0=0.0), sx * (l / 2 - 0.85), sy * (w / 2 - 0.1))
            parts.append((t, np.tile(_TYRE, (6, 1)), 0.0))
    # lamps: thin boxes on the front (white) and rear (red) faces
    for sx, lamp in ((1, (0.92, 0.92, 0.88)), (-1, (0.6, 0.05, 0.04))):
        for sy in (1, -1):
            lb = _offset(box_faces((0.04, 0.35, 0.12), z0=hood - 0.2), sx * (l / 2 - 0.02 - 0.06 * (sx > 0)), sy * (w / 2 - 0.3))
            parts.append((lb, np.tile(lamp, (6, 1)), -0.02))
    return [Part(_place(f, x, y, yaw), a, tid, bias) for f, a, bias in parts]


def solid_parts(s: Solid, ceiling_h: float, detail: bool = True, lot_centre=None) -> list[Part]:
    """Pillars (with a black/yellow hazard band; one blended band when not ``detail``) and walls
    (two-tone) as parts."""
    l, w, _ = s.size_m
    x, y = s.center_w
    col = np.asarray(s.colour, float)
    if s.kind == "wall":
        # only the face towards the lot centre can be seen; it is split into pieces so that the
        # projected (bent) edges stay close to the true curves near the horizon
        piece = 2.0 if detail else 5.0
        n = max(1, int(np.ceil(l / piece)))
        c, sn = np.cos(s.yaw_rad), np.sin(s.yaw_rad)
        normal = np.array([-sn, c])
        centre = np.asarray(lot_centre if lot_centre is not None else (x, y), float)
        side = 1.0 if normal @ (centre - np.array([x, y])) >= 0 else -1.0
        out = []
        for k in range(n):
            a0, a1 = -l / 2 + k * l / n, -l / 2 + (k + 1) * l / n
            for z0, z1, alb in ((0.0, 1.1, col), (1.1, ceiling_h, np.array([0.80, 0.80, 0.78]))):
                yy = side * w / 2
                quad = np.array([[a0, yy, z0], [a1, yy, z0], [a1, yy, z1], [a0, yy, z1]])
                if side > 0:  # keep the outward normal pointing into the lot
                    quad = quad[[1, 0, 3, 2]]
                out.append(Part(_place(quad[None], x, y, s.yaw_rad), alb[None], 0, 1e3))
        return out
    if s.kind in ("wheelstop", "kerb"):
        # low concrete bars painted in black/yellow bands (kerb pieces alternate as a whole)
        h = s.size_m[2]
        if s.kind == "kerb":
            stripe = int(round(x / 2)) % 2 == 0
            c = _HAZARD_YELLOW if stripe else (0.35, 0.35, 0.34)
            return [Part(_place(box_faces((l, w, h)), x, y, s.yaw_rad), np.tile(c, (6, 1)))]
        # one box (faces: bottom, top, -y, +x, +y, -x): yellow top and sides, black ends
        alb = np.array([_HAZARD_BLACK, _HAZARD_YELLOW, _HAZARD_YELLOW, _HAZARD_BLACK, _HAZARD_YELLOW, _HAZARD_BLACK])
        return [Part(_place(box_faces((l, w, h)), x, y, s.yaw_rad), alb)]
    parts = [Part(_place(box_faces((l, w, ceiling_h - 1.0), z0=1.0), x, y, s.yaw_rad), np.tile(col, (6, 1)))]
    if s.stripe and not detail:
        mix = (np.asarray(_HAZARD_YELLOW) + np.asarray(_HAZARD_BLACK)) / 2
        parts.append(Part(_place(box_faces((l, w, 1.0)), x, y, s.yaw_rad), np.tile(mix, (6, 1))))
    elif s.stripe:
        n = 4  # vertical bands per face on the lowest metre
        for k in range(n):
            a0, a1 = -l / 2 + k * l / n, -l / 2 + (k + 1) * l / n
            c = _HAZARD_YELLOW if k % 2 == 0 else _HAZARD_BLACK
            for rot in range(4):
                band = _frustum(a0, a1, -w / 2, w / 2, 0.0, a0, a1, -w / 2, w / 2, 1.0)
                # keep only the outer face of this band (y0 side), rotated onto each side of the pillar
                face = band[2:3]
                parts.append(Part(_place(face, x, y, s.yaw_rad + rot * np.pi / 2), np.array([c]), 0, -0.01))
    else:
        parts.append(Part(_place(box_faces((l, w, 1.0)), x, y, s.yaw_rad), np.tile(col * 0.8, (6, 1))))
    return parts


@dataclass(frozen=True)
class FaceSet:
    """Many parts flattened into face arrays for batched projection (F faces, P parts).

    ``faces`` (F, 4, 3), ``albedo`` (F, 3), ``object_id`` (F,) int, ``part`` (F,) part index,
    ``normals`` / ``centres`` (F, 3), ``boundary`` (F, 4 n, 3) subdivided edges, ``part_centroids``
    (P, 3) and ``part_bias`` (P,) for the painter's order.
    """

    faces: np.ndarray
    albedo: np.ndarray
    object_id: np.ndarray
    part: np.ndarray
    normals: np.ndarray
    centres: np.ndarray
    boundary: np.ndarray
    part_centroids: np.ndarray
    part_bias: np.ndarray

    @staticmethod
    def from_parts(parts: list[Part], subdiv: int) -> FaceSet:
        if not parts:
            z3 = np.zeros((0, 3))
            return FaceSet(np.zeros((0, 4, 3)), z3, np.zeros(0, int), np.zeros(0, int), z3, z3,
                           np.zeros((0, 4 * subdiv, 3)), z3, np.zeros(0))
        faces = np.concatenate([p.faces for p in parts])
        return FaceSet(
            faces, np.concatenate([p.albedo for p in parts]),
            np.concatenate([np.full(len(p.faces), p.object_id) for p in parts]),
            np.concatenate([np.full(len(p.faces), k) for k, p in enumerate(parts)]),
            face_normals(faces), faces.mean(axis=1), subdivide_boundary(faces, subdiv),
            np.array([p.centroid for p in parts]), np.array([p.bias for p in parts], float))

    def select_parts(self, keep_part: np.ndarray) -> FaceSet:
        """The faces of the parts where ``keep_part`` (P,) is True (part indices renumbered)."""
        fk = keep_part[self.part]
        new_index = np.cumsum(keep_part) - 1
        return FaceSet(self.faces[fk], self.albedo[fk], self.object_id[fk], new_index[self.part[fk]],
                       self.normals[fk], self.centres[fk], self.boundary[fk],
                       self.part_centroids[keep_part], self.part_bias[keep_part])

    @staticmethod
    def concat(a: FaceSet, b: FaceSet) -> FaceSet:
        n = len(a.part_centroids)
        return FaceSet(*(np.concatenate([getattr(a, f), getattr(b, f) + (n if f == "part" else 0)])
                         for f in ("faces", "albedo", "object_id", "part", "normals", "centres", "boundary",
                                   "part_centroids", "part_bias")))


def face_normals(faces: np.ndarray) -> np.ndarray:
    """(F, 4, 3) -> (F, 3) unit outward normals."""
    n = np.cross(faces[:, 1] - faces[:, 0], faces[:, 3] - faces[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def subdivide_boundary(faces: np.ndarray, n: int) -> np.ndarray:
    """(F, 4, 3) -> (F, 4 n, 3) points along the face boundary (n per edge), so that projecting them
    through a fisheye gives the bent edges."""
    t = (np.arange(n) / n)[None, None, :, None]
    a = faces[:, :, None, :]
    b = np.roll(faces, -1, axis=1)[:, :, None, :]
    return (a + (b - a) * t).reshape(len(faces), 4 * n, 3)

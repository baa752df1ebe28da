"""Procedural lot layout: turns a :class:`~linemark.data.presets.SynthConfig` and a seed into a World.

Across y (bottom to top) the lot is: wall row | aisle 0 | double row | aisle 1 | ... | wall row.
Along x: turning aisle | block of slots | cross aisle | block of slots | turning aisle.
All random choices come from the one ``numpy.random.Generator`` passed in, in a fixed order.
"""

from __future__ import annotations

import numpy as np

from linemark.data.presets import SynthConfig
from linemark.data.world import Light, Marking, PaintStroke, Row, Solid, TextMark, Vehicle, World
from linemark.landmarks import LandmarkType

END_AISLE_M = 7.5
CROSS_AISLE_M = 7.0
LANE_M = 3.0
SLOTS_PER_BLOCK = 14

_CAR_STYLES = {  # style: (length, width, height) means
    "sedan": (4.7, 1.82, 1.45), "hatch": (4.1, 1.76, 1.50), "suv": (4.8, 1.92, 1.72), "van": (5.0, 1.95, 1.95),
}
_CAR_COLOURS = [  # RGB 0..1: white, silver, grey, black, dark blue, red, beige, dark green
    (0.86, 0.86, 0.85), (0.66, 0.67, 0.69), (0.42, 0.43, 0.45), (0.08, 0.08, 0.09), (0.10, 0.16, 0.32),
    (0.55, 0.08, 0.07), (0.72, 0.66, 0.55), (0.12, 0.25, 0.18),
]
_CAR_COLOUR_P = [0.24, 0.2, 0.14, 0.2, 0.08, 0.06, 0.04, 0.04]
_WALLS = [(0.05, 0.52, 0.52), (0.82, 0.83, 0.82), (0.62, 0.66, 0.62), (0.20, 0.45, 0.30)]
_SLOT_GEOM = {"perpendicular": (2.5, 5.3), "angled": (2.7, 5.0), "parallel": (6.0, 2.4)}


class _Ids:
    def __init__(self) -> None:
        self.n = 0

    def __call__(self) -> int:
        self.n += 1
        return self.n


def _gaps(rng: np.random.Generator, length: float, rate: float) -> tuple[tuple[float, float], ...]:
    if rate <= 0:
        return ()
    k = rng.poisson(rate * length)
    starts = np.sort(rng.uniform(0, length, k))
    return tuple((float(s), float(s + rng.uniform(0.1, 0.6))) for s in starts)


def _stroke(rng, ids, cfg: SynthConfig, t: LandmarkType, pts, width=0.15, colour="white", dashed=False,
            role="", dash=(3.0, 3.0)) -> PaintStroke:
    pts = np.asarray(pts, float)
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    wear = float(np.clip(cfg.wear * rng.uniform(0.5, 1.5), 0.0, 0.9))
    return PaintStroke(ids(), t, pts, width, colour, dashed, dash, role, wear, _gaps(rng, length, cfg.gap_rate_per_m))


def _arrow(x: float, y: float, direction: float, length: float = 4.0) -> Marking:
    """A straight-ahead lane arrow polygon centred at (x, y) pointing along ``direction`` (+1/-1 in x)."""
    w, hw, head = 0.18, 0.45, 1.2
    s = length / 2
    local = np.array([[-s, -w], [s - head, -w], [s - head, -hw], [s, 0.0], [s - head, hw], [s - head, w], [-s, w]])
    local[:, 0] *= direction
    return Marking(local + [x, y], "white")


def _blocks(size_x: float) -> list[tuple[float, float]]:
    mid = size_x / 2
    return [(END_AISLE_M, mid - CROSS_AISLE_M / 2), (mid + CROSS_AISLE_M / 2, size_x - END_AISLE_M)]


def _car(rng, ids, x, y, yaw, row_id, parked=True, **kw) -> Vehicle:
    style = str(rng.choice(list(_CAR_STYLES), p=[0.45, 0.2, 0.28, 0.07]))
    l, w, h = _CAR_STYLES[style]
    size = (l * rng.uniform(0.95, 1.05), w * rng.uniform(0.97, 1.03), h * rng.uniform(0.96, 1.04))
    colour = _CAR_COLOURS[int(rng.choice(len(_CAR_COLOURS), p=_CAR_COLOUR_P))]
    colour = tuple(float(np.clip(c * rng.uniform(0.9, 1.1), 0, 1)) for c in colour)
    return Vehicle(ids(), (float(x), float(y)), float(yaw), size, colour, style, parked, row_id=row_id, **kw)


def _row(rng, ids, cfg, world_parts, row_id: int, kind: str, y_ent: float, facing: int, x_range, pillars: bool,
         style: dict):
    """Paint one row of slots whose entrance is at ``y_ent`` and which extends towards ``facing``
    (+1: slots lie at larger y than the entrance), and park cars in it."""
    strokes, texts, solids, vehicles = world_parts
    slot_w, depth = _SLOT_GEOM[kind]
    y_back = y_ent + facing * depth
    x0, x1 = x_range
    n = int((x1 - x0) // slot_w)
    xs = x0 + (x1 - x0 - n * slot_w) / 2 + slot_w * np.arange(n + 1)
    pw = style["parking_w"]
    strokes.append(_stroke(rng, ids, cfg, LandmarkType.PARKING, [[xs[0], y_ent], [xs[-1], y_ent]], pw, role="longitudinal"))
    if kind != "parallel":
        strokes.append(_stroke(rng, ids, cfg, LandmarkType.PARKING, [[xs[0], y_back], [xs[-1], y_back]], pw,
                               role="longitudinal"))
    lean = np.deg2rad(30.0) if kind == "angled" else 0.0
    for xd in xs:
        if kind == "parallel":
            pts = [[xd, y_ent], [xd, y_ent + facing * 0.6]]
        else:
            pts = [[xd, y_ent], [xd + depth * np.tan(lean), y_back]]
        strokes.append(_stroke(rng, ids, cfg, LandmarkType.PARKING, pts, pw, role="divider"))
    for k in range(n):
        xc = (xs[k] + xs[k + 1]) / 2
        if kind != "parallel" and rng.random() < 0.7:
            texts.append(TextMark(f"{rng.integers(1, 400):03d}", (xc + 0.6 * depth * np.tan(lean), y_back - facing * 0.8),
                                  0.0 if facing > 0 else np.pi, 0.45))
        if kind == "perpendicular" and style["wheel_stops"]:
            # wheel stop (black/yellow concrete bar) 0.8 m inside the slot end
            solids.append(Solid("wheelstop", (float(xc), float(y_back - facing * 0.8)), (1.5, 0.15, 0.12), 0.0,
                                (0.75, 0.6, 0.1), stripe=True))
        if pillars and k % 3 == 0 and k > 0:
            ps = style["pillar_m"]
            solids.append(Solid("pillar", (float(xs[k]), float(y_back + facing * (ps / 2 + 0.0))), (ps, ps, 3.0), 0.0,
                                (0.0, 0.0, 0.0), stripe=True))
        if rng.random() >= cfg.occupancy:
            continue
        if kind == "parallel":
            car = _car(rng, ids, 0, 0, 0, row_id)
            yc = y_ent + facing * (depth / 2 + rng.uniform(-0.1, 0.15))
            vehicles.append(_car_at(car, xc + rng.uniform(-0.3, 0.3), yc, np.pi * rng.integers(0, 2) + rng.normal(0, 0.02)))
        else:
            car = _car(rng, ids, 0, 0, 0, row_id)
            into = np.array([np.tan(lean), facing], float)
            into /= np.linalg.norm(into)
            yaw = float(np.arctan2(into[1], into[0]) + (np.pi if rng.random() < 0.35 else 0.0) + rng.normal(0, 0.03))
            along = depth / abs(into[1]) - car.size_m[0] / 2 - rng.uniform(0.15, 0.45)
            ent = np.array([xc, y_ent]) + into * along
            vehicles.append(_car_at(car, ent[0] + rng.uniform(-0.15, 0.15), ent[1], yaw))
    return Row(row_id, kind, (float(xs[0]), float(xs[-1])), float(y_ent), float(y_back))


def _car_at(car: Vehicle, x: float, y: float, yaw: float) -> Vehicle:
    return Vehicle(car.track_id, (float(x), float(y)), float(yaw), car.size_m, car.colour, car.style, True, row_id=car.row_id)


def build_world(cfg: SynthConfig, rng: np.random.Generator) -> World:
    """A lot of ``cfg.num_aisles`` aisles with slot rows between them (see the module docstring)."""
    ids = _Ids()
    # per-lot paint and pillar style (real garages paint 10-30 cm lines)
    style = {"parking_w": float(rng.uniform(0.10, 0.20)), "lane_w": float(rng.uniform(0.12, 0.20)),
             "median_w": float(rng.uniform(0.15, 0.30)), "median_double_w": float(rng.uniform(0.10, 0.15)),
             "pillar_m": float(rng.uniform(0.6, 0.9)), "wheel_stops": bool(rng.random() < 0.6)}
    strokes: list[PaintStroke] = []
    texts: list[TextMark] = []
    solids: list[Solid] = []
    vehicles: list[Vehicle] = []
    markings: list[Marking] = []
    rows: list[Row] = []
    kinds = ["perpendicular", "angled", "parallel"]
    p_kind = np.asarray(cfg.slot_weights, float) / np.sum(cfg.slot_weights)
    aisle_kinds = [str(rng.choice(["median", "dashed", "four"], p=[0.45, 0.4, 0.15])) for _ in range(cfg.num_aisles)]
    row_kinds = [str(rng.choice(kinds, p=p_kind)) for _ in range(2 * cfg.num_aisles)]
    size_x = 2 * END_AISLE_M + CROSS_AISLE_M + 2 * SLOTS_PER_BLOCK * 2.5
    blocks = _blocks(size_x)
    parking_colour = "yellow" if rng.random() < cfg.yellow_parking else "white"
    parts = (strokes, texts, solids, vehicles)
    y = 0.6
    aisles_y: list[tuple[float, float]] = []
    for a in range(cfg.num_aisles):
        # row below aisle a (its entrance at the aisle's lower edge)
        kind_lo = row_kinds[2 * a]
        depth_lo = _SLOT_GEOM[kind_lo][1]
        y_ent = y + depth_lo
        for xr in blocks:
            rows.append(_row(rng, ids, cfg, parts, len(rows), kind_lo, y_ent, -1, xr, True, style))
        ka = aisle_kinds[a]
        width = 4 * LANE_M + 0.3 if ka == "four" else 2 * LANE_M + 0.3
        y0, y1 = y_ent, y_ent + width
        aisles_y.append((y0, y1))
        yc = (y0 + y1) / 2
        spans = [(0.0 + END_AISLE_M, size_x - END_AISLE_M)] if cfg.lines_through_cross_aisle else blocks
        for xa, xb in spans:
            xa, xb = xa + 1.0, xb - 1.0
            if ka in ("median", "four"):
                if rng.random() < 0.7:
                    for off in (-style["median_double_w"], style["median_double_w"]):
                        strokes.append(_stroke(rng, ids, cfg, LandmarkType.MEDIAN, [[xa, yc + off], [xb, yc + off]],
                                               width=style["median_double_w"], colour="yellow"))
                else:
                    strokes.append(_stroke(rng, ids, cfg, LandmarkType.MEDIAN, [[xa, yc], [xb, yc]],
                                           width=style["median_w"], colour="yellow"))
            else:
                strokes.append(_stroke(rng, ids, cfg, LandmarkType.LANE, [[xa, yc], [xb, yc]], style["lane_w"], dashed=True,
                                       dash=(float(rng.choice([2.0, 3.0, 4.0])), float(rng.choice([2.0, 3.0, 4.0])))))
            if ka == "four":
                for off in (-LANE_M - 0.05, LANE_M + 0.05):
                    strokes.append(_stroke(rng, ids, cfg, LandmarkType.LANE, [[xa, yc + off], [xb, yc + off]], style["lane_w"],
                                           dashed=True))
            for xm in np.arange(xa + 6.0, xb - 4.0, 18.0):
                markings.append(_arrow(xm, yc - LANE_M / 2, +1))
                markings.append(_arrow(xm + 9.0, yc + LANE_M / 2, -1))
        # row above the aisle
        kind_hi = row_kinds[2 * a + 1]
        for xr in blocks:
            rows.append(_row(rng, ids, cfg, parts, len(rows), kind_hi, y1, +1, xr, True, style))
        y = y1 + _SLOT_GEOM[kind_hi][1] + (0.0 if a == cfg.num_aisles - 1 else 0.8)  # gap between back lines
    size_y = y + 0.6
    if cfg.lines_through_cross_aisle:
        # the parking lines continue across the cross aisle so the ego crosses them at right angles
        for r0, r1 in zip(rows[::2], rows[1::2], strict=True):
            strokes.append(_stroke(rng, ids, cfg, LandmarkType.PARKING, [[r0.x_range[1], r0.y_entrance],
                                   [r1.x_range[0], r1.y_entrance]], style["parking_w"], colour=parking_colour,
                                   role="longitudinal"))
    for s in (  # walls (thin boxes)
        Solid("wall", (size_x / 2, 0.15), (size_x, 0.3, 3.2), 0.0, _WALLS[0]),
        Solid("wall", (size_x / 2, size_y - 0.15), (size_x, 0.3, 3.2), 0.0, _WALLS[0]),
        Solid("wall", (0.15, size_y / 2), (size_y, 0.3, 3.2), np.pi / 2, _WALLS[0]),
        Solid("wall", (size_x - 0.15, size_y / 2), (size_y, 0.3, 3.2), np.pi / 2, _WALLS[0]),
    ):
        solids.append(s)
    # kerbs along the two long walls (the wall rows' slot ends), in 2 m pieces
    for yk in (0.45, size_y - 0.45):
        for xk in np.arange(0.5, size_x - 2.5, 2.0):
            solids.append(Solid("kerb", (float(xk + 1.0), float(yk)), (2.0, 0.3, 0.15), 0.0, (0.75, 0.6, 0.1), stripe=True))
    wall_colour = _WALLS[int(rng.integers(len(_WALLS)))]
    solids = [Solid(s.kind, s.center_w, s.size_m, s.yaw_rad, wall_colour if s.kind in ("wall", "pillar") else s.colour,
                    s.stripe) for s in solids]
    # ceiling light tubes along every lane, 1.2 m long every 4 m
    lights: list[Light] = []
    p_on = {"day": 0.97, "dim": 0.75, "night": 0.25}[cfg.lighting]
    tube_len = float(rng.choice([1.2, 2.4]))
    tube_gap = tube_len + float(rng.uniform(1.5, 3.0))
    for y0, y1 in aisles_y:
        for yl in np.linspace(y0 + 1.2, y1 - 1.2, 2 if y1 - y0 < 8 else 3):
            for xl in np.arange(2.0, size_x - 2.0, tube_gap):
                lights.append(Light((float(xl), float(yl)), (float(xl + tube_len), float(yl)), bool(rng.random() < p_on)))
    for xl in (END_AISLE_M / 2, size_x / 2, size_x - END_AISLE_M / 2):
        for yl in np.arange(2.0, size_y - 2.0, 4.0):
            lights.append(Light((float(xl), float(yl)), (float(xl), float(yl + 1.2)), bool(rng.random() < p_on)))
    # moving cars: along a lane of a random aisle, either direction
    for _ in range(cfg.num_moving):
        y0, y1 = aisles_y[int(rng.integers(len(aisles_y)))]
        direction = 1 if rng.random() < 0.5 else -1
        ly = (y0 + y1) / 2 - direction * LANE_M / 2 + rng.normal(0, 0.15)
        path = np.array([[1.0, ly], [size_x - 1.0, ly]])[:: direction]
        car = _car(rng, ids, 0, 0, 0, -1)
        vehicles.append(Vehicle(car.track_id, (0.0, 0.0), 0.0, car.size_m, car.colour, car.style, False,
                                path, float(rng.uniform(0, size_x * 0.8)), float(rng.uniform(1.5, 3.5))))
    floor_grey = rng.uniform(0.33, 0.52)
    palette = {
        "floor": tuple(float(x) for x in floor_grey * rng.uniform([0.98, 0.99, 0.98], [1.02, 1.01, 1.03])),
        "floor_green": bool(rng.random() < 0.2),
        "gloss": float(rng.uniform(0.05, 0.25)),
        "parking_colour": parking_colour,
        "wall": wall_colour,
        "ego_colour": _CAR_COLOURS[int(rng.choice([0, 1, 2, 4]))],
    }
    if parking_colour == "yellow":
        strokes = [PaintStroke(s.instance_id, s.type, s.points_w, s.width_m, "yellow", s.dashed, s.dash_m, s.role,
                               s.wear, s.gaps) if s.type == LandmarkType.PARKING else s for s in strokes]
    return World((float(size_x), float(size_y)), strokes, markings, texts, solids, vehicles, rows, lights,
                 aisles_y, 2.9, palette)

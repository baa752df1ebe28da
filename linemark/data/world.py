"""The procedural parking lot: painted landmarks, distractor markings and solid objects, in world metres.

World frame: z up, ground at z = 0, the lot spans [0, size_x] x [0, size_y]; driving aisles run along x.
Across y the lot is a stack of bands (see :func:`build_world`): parking rows (perpendicular, angled or
parallel slots) and aisles (two lanes split by a median or a dashed lane line, or four lanes), with a
cross aisle in the middle and turning aisles at both x ends. Paint follows paper §3.1: the parking
line runs along the slot entrances (and the slot ends), slot dividers cross it, lane lines split
lanes, median lines split directions (double yellow when ``double_median``).

Everything here is data (frozen dataclasses); :mod:`linemark.data.layout` builds it from a preset.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from linemark.landmarks import LandmarkType


@dataclass(frozen=True)
class PaintStroke:
    """One painted line: polyline ``points_w`` (K, 2) world metres, ``width_m`` wide.

    Dashed strokes paint ``dash_m[0]`` on, ``dash_m[1]`` off along the polyline from its start.
    ``wear`` in [0, 1]: paint fading; ``gaps`` (M, 2) arc-length intervals where the paint is broken
    (worn away) -- the ground truth still holds the whole line (the designed marking).
    """

    instance_id: int
    type: LandmarkType
    points_w: np.ndarray
    width_m: float = 0.15
    colour: str = "white"
    dashed: bool = False
    dash_m: tuple[float, float] = (3.0, 3.0)
    role: str = ""
    wear: float = 0.0
    gaps: tuple[tuple[float, float], ...] = ()

    def pieces(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Painted straight pieces [(p0 (2,), p1 (2,)), ...] (dashes split, gaps not removed)."""
        pts = np.asarray(self.points_w, float)
        out: list[tuple[np.ndarray, np.ndarray]] = []
        s0 = 0.0
        on, off = self.dash_m
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            seg = float(np.linalg.norm(b - a))
            if seg < 1e-9:
                continue
            d = (b - a) / seg
            if not self.dashed:
                out.append((a, b))
            else:
                # dash phase runs continuously along the whole polyline
                t = -((s0) % (on + off))
                while t < seg:
                    lo, hi = max(t, 0.0), min(t + on, seg)
                    if hi > lo + 1e-6:
                        out.append((a + d * lo, a + d * hi))
                    t += on + off
            s0 += seg
        return out


@dataclass(frozen=True)
class Marking:
    """A painted distractor (arrow, stop bar, hatching): polygon (K, 2) world metres, no GT class."""

    polygon_w: np.ndarray
    colour: str = "white"


@dataclass(frozen=True)
class TextMark:
    """Painted text (slot numbers, 'EXIT'): centre (2,), reading direction ``yaw_rad``, glyph height."""

    text: str
    center_w: tuple[float, float]
    yaw_rad: float
    height_m: float = 0.6
    colour: str = "white"


@dataclass(frozen=True)
class Solid:
    """A box-like solid on the ground: centre (x, y) world metres, ``size_m`` (l, w, h), yaw about z.

    ``kind``: 'pillar', 'kerb', 'wall'. ``colour`` RGB floats 0..1; ``stripe`` True paints the
    black/yellow hazard band of garage pillars and kerbs.
    """

    kind: str
    center_w: tuple[float, float]
    size_m: tuple[float, float, float]
    yaw_rad: float
    colour: tuple[float, float, float]
    stripe: bool = False


@dataclass(frozen=True)
class Vehicle:
    """A car: ``size_m`` (length, width, height), body ``colour`` RGB 0..1, ``style`` (cabin shape).

    Parked cars stand at ``center_w``/``yaw_rad``; moving cars follow ``path_w`` (K, 2) from
    ``start_s`` metres along it at ``speed_mps``.
    """

    track_id: int
    center_w: tuple[float, float]
    yaw_rad: float
    size_m: tuple[float, float, float]
    colour: tuple[float, float, float]
    style: str = "sedan"
    parked: bool = True
    path_w: np.ndarray | None = None
    start_s: float = 0.0
    speed_mps: float = 0.0
    row_id: int = -1

    def pose_at(self, t_s: float) -> tuple[float, float, float] | None:
        """(x, y, yaw) at time ``t_s``; None once a moving car has left the end of its path."""
        if self.parked or self.path_w is None:
            return (self.center_w[0], self.center_w[1], self.yaw_rad)
        s = self.start_s + self.speed_mps * t_s
        p = np.asarray(self.path_w, float)
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        if s < 0 or s > cum[-1]:
            return None
        k = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(seg) - 1))
        d = (p[k + 1] - p[k]) / max(seg[k], 1e-9)
        q = p[k] + d * (s - cum[k])
        return (float(q[0]), float(q[1]), float(np.arctan2(d[1], d[0])))


@dataclass(frozen=True)
class Row:
    """A row of parking slots (for the vehicle-boundary line ids and the tests)."""

    row_id: int
    kind: str  # 'perpendicular' | 'angled' | 'parallel'
    x_range: tuple[float, float]
    y_entrance: float
    y_back: float


@dataclass(frozen=True)
class Light:
    """A ceiling light tube from ``a`` to ``b`` (x, y) world metres; ``on`` False = broken/off."""

    a: tuple[float, float]
    b: tuple[float, float]
    on: bool = True


@dataclass(frozen=True)
class World:
    """The static parking lot (``vehicles`` includes the moving ones) plus its look (``palette``)."""

    size_m: tuple[float, float]
    strokes: list[PaintStroke]
    markings: list[Marking] = field(default_factory=list)
    texts: list[TextMark] = field(default_factory=list)
    solids: list[Solid] = field(default_factory=list)
    vehicles: list[Vehicle] = field(default_factory=list)
    rows: list[Row] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    aisles_y: list[tuple[float, float]] = field(default_factory=list)
    ceiling_h_m: float = 2.9
    palette: dict = field(default_factory=dict)

    def vehicles_at(self, t_s: float) -> list[tuple[Vehicle, tuple[float, float, float]]]:
        """[(vehicle, (x, y, yaw))] present at time ``t_s``."""
        out = []
        for v in self.vehicles:
            pose = v.pose_at(t_s)
            if pose is not None:
                out.append((v, pose))
        return out

"""The ego car's drive through the lot: a smooth route along the lanes with turns and stops.

The route is a polyline of lane centres (right-hand traffic) joined through the turning aisles, with
every corner replaced by a circular arc; a speed profile (cruise, curvature limit, stops, bounded
acceleration) is integrated in time and sampled at the frame rate, giving ``T_world_ego`` per frame.
Routes (``SynthConfig.route``, :data:`~linemark.data.presets.ROUTES`): ``aisles`` starts from rest somewhere in the first half of an
aisle, so a short clip (the training data's 50 frames) drives straight; ``turns`` is the same drive cut
:data:`TURN_LEAD_M` before the aisle's end and entered at speed, so a short clip turns into the turning
aisle (the lines sweep through every angle in the BEV); ``end_aisle`` is the ``turns`` drive joined
:data:`END_AISLE_SKIP_M` further on, at the end of that turn, so a short clip drives along the turning aisle past
the rows' ends (their entrance lines cross its path in short pieces); ``perpendicular`` drives along the cross aisle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linemark.data.layout import END_AISLE_M, LANE_M
from linemark.data.presets import SynthConfig
from linemark.data.world import World
from linemark.geometry.transforms import se2_to_T

TURN_RADIUS_M = 3.2
TURN_LEAD_M = (3.0, 9.0)  # route 'turns': the start's distance before the aisle's end (the corner), uniform
# route 'end_aisle': the drive of 'turns' started TURN_LEAD_M[1] before the corner, joined this far along it
# (uniform, metres): from just before the turn (whose arc begins TURN_RADIUS_M before the corner) to a few metres
# into the turning aisle
END_AISLE_SKIP_M = (5.0, 15.0)
A_LAT = 0.9       # m/s^2 lateral comfort limit
ACCEL, DECEL = 0.8, 1.1


@dataclass(frozen=True)
class EgoTrajectory:
    """``timestamps_s`` (N,), ``poses_se2`` (N, 3) world (x, y, yaw), ``speed_mps`` (N,)."""

    timestamps_s: np.ndarray
    poses_se2: np.ndarray
    speed_mps: np.ndarray

    def T_world_ego(self, i: int) -> np.ndarray:
        x, y, yaw = self.poses_se2[i]
        return se2_to_T(x, y, yaw)


def _lane_y(aisle: tuple[float, float], direction: int) -> float:
    return (aisle[0] + aisle[1]) / 2 - direction * LANE_M / 2


def _route_points(world: World, cfg: SynthConfig, rng: np.random.Generator, min_length: float) -> np.ndarray:
    sx, _ = world.size_m
    aisles = world.aisles_y
    xl, xr = END_AISLE_M / 2, sx - END_AISLE_M / 2
    if cfg.route == "perpendicular":
        xm = sx / 2 + 1.2
        lo, hi = _lane_y(aisles[0], +1), _lane_y(aisles[-1], -1)
        # start in the cross aisle heading +y: the aisles' lines pass under the car at right angles
        loop = [(xm, hi), (xl + 0.6, hi), (xl + 0.6, lo), (xm, lo)]
        pts = [(xm, lo + rng.uniform(0.0, 0.3) * (hi - lo))]
        while _length(pts) < min_length:
            pts += loop
        return np.array(pts)
    a = int(rng.integers(len(aisles)))
    direction = 1
    # 'turns': the clip starts TURN_LEAD_M before the aisle's end, where the route turns into the next aisle
    if cfg.route == "turns":
        x = xr - rng.uniform(*TURN_LEAD_M)
    elif cfg.route == "end_aisle":
        x = xr - TURN_LEAD_M[1]
    else:
        x = rng.uniform(xl + 2, sx / 2)
    pts = [(x, _lane_y(aisles[a], direction))]
    while _length(pts) < min_length:
        end = xr if direction > 0 else xl
        pts.append((end, _lane_y(aisles[a], direction)))
        b = int(rng.choice([k for k in range(len(aisles)) if k != a])) if len(aisles) > 1 else a
        direction = -direction
        pts.append((end, _lane_y(aisles[b], direction)))
        a = b
    return np.array(pts)


def _length(pts) -> float:
    p = np.asarray(pts, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def _fillet(pts: np.ndarray, radius: float, step: float = 0.05) -> np.ndarray:
    """Dense (M, 2) path through ``pts`` with each corner replaced by an arc of ``radius``."""
    out = [pts[0]]
    for k in range(1, len(pts) - 1):
        a, b, c = pts[k - 1], pts[k], pts[k + 1]
        d0 = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        d1 = (c - b) / max(np.linalg.norm(c - b), 1e-9)
        turn = np.arctan2(d0[0] * d1[1] - d0[1] * d1[0], d0 @ d1)
        if abs(turn) < 1e-6:
            out.append(b)
            continue
        r = min(radius, 0.45 * np.linalg.norm(b - a) / max(np.tan(abs(turn) / 2), 1e-9),
                0.45 * np.linalg.norm(c - b) / max(np.tan(abs(turn) / 2), 1e-9))
        cut = r * np.tan(abs(turn) / 2)
        p0 = b - d0 * cut
        normal = np.array([-d0[1], d0[0]]) * np.sign(turn)
        centre = p0 + normal * r
        ang0 = np.arctan2(p0[1] - centre[1], p0[0] - centre[0])
        n = max(2, int(abs(turn) * r / step))
        for t in np.linspace(0, turn, n):
            out.append(centre + r * np.array([np.cos(ang0 + t), np.sin(ang0 + t)]))
    out.append(pts[-1])
    path = np.array(out)
    # resample at a fixed step
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    path = path[keep]
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    s = np.arange(0.0, cum[-1], step)
    return np.stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])], axis=1)


def plan_trajectory(world: World, cfg: SynthConfig, frames: int, rng: np.random.Generator) -> EgoTrajectory:
    """``frames`` poses at ``cfg.fps`` along a random route (seeded by ``rng``)."""
    dt = 1.0 / cfg.fps
    cruise = cfg.speed_mps * rng.uniform(0.85, 1.15)
    skip = rng.uniform(*END_AISLE_SKIP_M) if cfg.route == "end_aisle" else 0.0
    need = cruise * frames * dt * 1.3 + 30.0 + skip
    path = _fillet(_route_points(world, cfg, rng, need), TURN_RADIUS_M)
    step = 0.05
    # lateral weave of a human driver: +-0.15 m over ~25 m, faded out in curves
    hd = np.gradient(path, axis=0)
    heading = np.unwrap(np.arctan2(hd[:, 1], hd[:, 0]))
    curv = np.abs(np.gradient(heading)) / step
    s_all = np.arange(len(path)) * step
    weave = 0.15 * np.sin(2 * np.pi * s_all / rng.uniform(20, 35) + rng.uniform(0, 6.3))
    weave *= np.clip(1 - curv * 4, 0, 1)
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    path = path + normal * weave[:, None]
    hd = np.gradient(path, axis=0)
    heading = np.unwrap(np.arctan2(hd[:, 1], hd[:, 0]))
    curv = np.abs(np.gradient(heading)) / step
    # speed limit from curvature, looked ahead by the braking distance
    v_lim = np.minimum(cruise, np.sqrt(A_LAT / np.maximum(curv, 1e-6)))
    v_lim = _lookahead_limit(v_lim, step)
    stops = []
    s_end = s_all[-1]
    for s0 in np.arange(15.0, s_end - 10, 35.0):
        if rng.random() < cfg.stop_probability:
            stops.append((s0 + rng.uniform(-5, 5), rng.uniform(1.5, 4.0)))
    # 'turns' and 'end_aisle' start at speed (a clip out of a longer drive), the others from rest
    t, s = 0.0, skip
    v = float(v_lim[min(int(skip / step), len(path) - 1)]) if cfg.route in ("turns", "end_aisle") else 0.0
    sub = 4
    ts, poses, speeds = [], [], []
    stop_k, hold = 0, 0.0
    for _ in range(frames):
        ts.append(t)
        k = min(int(s / step), len(path) - 1)
        poses.append((path[k, 0], path[k, 1], heading[k]))
        speeds.append(v)
        for _ in range(sub):
            h = dt / sub
            target = v_lim[min(int(s / step), len(path) - 1)]
            if stop_k < len(stops):
                ds = stops[stop_k][0] - s
                if ds <= 0.02:
                    hold += h
                    target = 0.0
                    v = 0.0
                    if hold >= stops[stop_k][1]:
                        stop_k, hold = stop_k + 1, 0.0
                else:
                    target = min(target, np.sqrt(2 * DECEL * ds))
            v = min(v + ACCEL * h, target) if target > v else max(v - DECEL * 2 * h, target)
            s = min(s + v * h, s_end)
            t += h
    return EgoTrajectory(np.asarray(ts), np.asarray(poses), np.asarray(speeds))


def _lookahead_limit(v_lim: np.ndarray, step: float) -> np.ndarray:
    """Backward pass so that the car brakes (DECEL) before reaching a slower section."""
    out = v_lim.copy()
    for k in range(len(out) - 2, -1, -1):
        out[k] = min(out[k], np.sqrt(out[k + 1] ** 2 + 2 * DECEL * step))
    return out

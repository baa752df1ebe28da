"""One frame's line fitting: BEV masks + vehicle boxes -> raw :class:`~linemark.structures.LineDetections`.

Order (paper §3.2.3): lane and median lines first (their rotation angle gives the aisle direction),
then the longitudinal parking lines at that angle, then the stationary-vehicle boundary lines.
With ``method="oriented"`` (the default) solid lines (parking, median) are cut where their paint stops for
``split_gap_m`` (:mod:`linemark.fitting.gaps`). Lines shorter than ``min_line_length_m`` (solid ones with
"oriented": ``min_solid_length_m``) are dropped. Non-finite input never crashes: an empty or all-background mask gives no lines.
"""

from __future__ import annotations

import math

import numpy as np

from linemark.fitting.boundary import BOUNDARY_DIRECTION_PX, boundary_segments, fit_boundary
from linemark.fitting.config import FittingConfig
from linemark.fitting.gaps import SOLID_TYPES, extend_to_paint, runs_along, split_at_gaps
from linemark.fitting.lines import FittedLine, detections_from_lines, doubled_angle_sum
from linemark.fitting.oriented import fit_oriented
from linemark.fitting.parking import fit_parking
from linemark.fitting.scanline import fit_scanlines, scan_runs
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import Rig
from linemark.landmarks import LandmarkType, MaskClass
from linemark.structures import BevMasks, LineDetections, VehicleBoxes


def aisle_heading_of(det: LineDetections, prior_rad: float | None = None,
                     cluster_deg: float = FittingConfig.aisle_cluster_deg) -> float | None:
    """The aisle angle (ego heading, rad, mod pi) of the lane and median lines of ``det``, weighted by their
    extent (:func:`aisle_angle`, with the prior ``prior_rad``); None if there are none."""
    sel = (det.type == int(LandmarkType.LANE)) | (det.type == int(LandmarkType.MEDIAN))
    if not np.any(sel):
        return None
    w = np.linalg.norm(det.extent_m[sel, 1] - det.extent_m[sel, 0], axis=1)
    return aisle_angle(w.tolist(), det.heading_rad[sel].tolist(), prior_rad, cluster_deg)


def aisle_angle(weights: list[float], headings_rad: list[float], prior_rad: float | None = None,
                cluster_deg: float = FittingConfig.aisle_cluster_deg) -> float | None:
    """The aisle angle (rad, mod pi) of lines with these (N,) weights (lengths) and headings (rad): their
    weighted mean angle, where they agree. Lines whose angles lie more than ``cluster_deg`` from every
    cluster's mean start a cluster of their own (greedy, longest line first); with more than one cluster the
    angle is the mean of the cluster nearest ``prior_rad`` (the last frames' aisle angle, carried by odometry)
    or, without a prior, of the heaviest one. So at a lot's end, where the crossing aisles' lines meet a false
    line along an angled row's divider, the parking lines are still traversed along the aisle they were
    seen along. ``cluster_deg`` 0: the mean of all. None when the weights sum to no direction."""
    if cluster_deg > 0 and len(weights) > 1:
        tol = math.radians(cluster_deg)
        sums: list[complex] = []
        members: list[list[int]] = []
        for i in sorted(range(len(weights)), key=lambda k: -weights[k]):
            a = headings_rad[i]
            near = [(_angle_gap(a, math.atan2(z.imag, z.real) / 2), c) for c, z in enumerate(sums) if abs(z) > 0]
            gap, c = min(near) if near else (math.inf, -1)
            if gap <= tol:
                sums[c] += weights[i] * complex(math.cos(2 * a), math.sin(2 * a))
                members[c].append(i)
            else:
                sums.append(weights[i] * complex(math.cos(2 * a), math.sin(2 * a)))
                members.append([i])
        if len(members) > 1:
            if prior_rad is not None and math.isfinite(prior_rad):
                best = min(range(len(sums)), key=lambda c: _angle_gap(prior_rad, math.atan2(sums[c].imag, sums[c].real) / 2))
            else:
                best = max(range(len(sums)), key=lambda c: sum(weights[i] for i in members[c]))
            weights = [weights[i] for i in members[best]]
            headings_rad = [headings_rad[i] for i in members[best]]
    z = doubled_angle_sum(weights, headings_rad)
    return math.atan2(z.imag, z.real) / 2 if abs(z) > 0 else None


def _angle_gap(a: float, b: float) -> float:
    """|a - b| between two line angles (rad), mod pi: in [0, pi / 2]."""
    return abs((a - b + math.pi / 2) % math.pi - math.pi / 2)


def fit_painted(labels: np.ndarray, cfg: FittingConfig, m_per_px: float,
                aisle_heading_rad: float | None = None) -> list[FittedLine]:
    """Lane, median and longitudinal parking lines of a (H, W) class-id mask. The parking lines are
    traversed along the lane/median lines' angle (:func:`aisle_angle`: where they disagree, the cluster nearest
    ``aisle_heading_rad``); without any, along ``aisle_heading_rad`` (a prior, e.g. the last frames' aisle angle
    carried by odometry), else along the ego heading. With a prior and ``grid_tolerance_deg``, lane and median
    lines more than that off both the prior and the prior + 90 deg are dropped (:func:`on_grid`)."""
    out: list[FittedLine] = []
    for t in (LandmarkType.LANE, LandmarkType.MEDIAN):
        cls = int(t.mask_class)
        # the scan-line runs first (only the scan lines are compared with the class id); the whole class
        # mask is made only when the component analysis needs it (a group to rotate, oblique dashes)
        runs = scan_runs(labels, cfg.scan_interval_px, cfg.min_run_px, class_id=cls)
        if len(runs.run_scan) == 0:         # nothing on the scan lines: no line (as Algorithm 1 on the mask)
            continue
        if cfg.method == "paper":
            out.extend(fit_scanlines(None, t, cfg, runs=runs).lines)
        else:
            out.extend(fit_oriented(None, t, cfg, runs=runs, make_mask=lambda cls=cls: labels == cls))
    shape = labels.shape
    # Algorithm 1 exactly: no cutting at gaps, one minimum length, the mean angle of all lines, none dropped
    paper = cfg.method == "paper"

    def long_enough(ln: FittedLine) -> bool:
        if paper:
            return ln.length_px * m_per_px >= cfg.min_line_length_m
        return ln.length_px * m_per_px >= _min_length(ln, cfg, shape)

    out = split_at_gaps(out, labels, cfg, m_per_px, keep=long_enough, cut=not paper)
    if not paper and cfg.grid_tolerance_deg > 0 and aisle_heading_rad is not None and math.isfinite(aisle_heading_rad):
        out = [ln for ln in out if on_grid(ln, aisle_heading_rad, cfg.grid_tolerance_deg)]
    heading = painted_aisle_heading(out, aisle_heading_rad, cfg.aisle_clusters_deg)
    park = fit_parking(labels == int(MaskClass.PARKING), cfg, m_per_px, heading)
    if not paper and cfg.parking_extend_m > 0:
        # a parking line too short to keep, whose paint goes on beside it: its extent is where the paint is;
        # not one on a lane or median line (the network's two classes on one stroke: one of them is false)
        reach, gap, tol = cfg.parking_extend_m / m_per_px, cfg.parking_extend_gap_m / m_per_px, cfg.extent_tolerance_px
        park = [ln if long_enough(ln) or any(runs_along(ln, other, tol) for other in out)
                else extend_to_paint(ln, labels, tol, reach, gap) for ln in park]
    park = split_at_gaps(park, labels, cfg, m_per_px, keep=long_enough, cut=not paper)
    if not paper and cfg.stroke_tolerance_px > 0 and park and out:
        out, park = one_class_per_stroke(out, park, cfg.stroke_tolerance_px)
    out.extend(park)
    return out


def one_class_per_stroke(aisle: list[FittedLine], park: list[FittedLine], tol: float
                         ) -> tuple[list[FittedLine], list[FittedLine]]:
    """Lane / median lines ``aisle`` and parking lines ``park`` of one frame -> both without the lines that lie on
    a longer line of the other kind (:func:`~linemark.fitting.gaps.runs_along` within ``tol`` px across, over at
    least half the shorter one). A painted stroke has one class, so where the network painted one stroke in two,
    e.g. a slot's entrance line partly as median, the class it painted over the longer stretch is kept: the other
    line is a false one of its type (the parking line would also be missed there as its own type if it were
    the shorter piece)."""
    drop_a: set[int] = set()
    drop_p: set[int] = set()
    for i, a in enumerate(aisle):
        for j, p in enumerate(park):
            if a.length_px <= p.length_px:
                if runs_along(a, p, tol):
                    drop_a.add(i)
            elif runs_along(p, a, tol):
                drop_p.add(j)
    if not drop_a and not drop_p:
        return aisle, park
    return ([ln for i, ln in enumerate(aisle) if i not in drop_a], [ln for j, ln in enumerate(park) if j not in drop_p])


def on_grid(line: FittedLine, aisle_heading_rad: float, tolerance_deg: float) -> bool:
    """Whether ``line`` runs within ``tolerance_deg`` of the aisle angle or of the angle across it (ego heading,
    rad): a garage's lane and median lines run along its aisles, and those of the cross aisles across them. A
    line at neither is no lane or median line (an angled row's slot divider painted as one, seen end-on at the
    lot's end), whatever the network painted."""
    du, dv = line.direction_px.tolist()
    gap = _angle_gap(math.atan2(-du, -dv), aisle_heading_rad)       # (ego heading of BEV direction (du, dv))
    return min(gap, math.pi / 2 - gap) <= math.radians(tolerance_deg)


BORDER_PX = 10.0   # a line end this close to the BEV's edge is cut by the view


def _min_length(line: FittedLine, cfg: FittingConfig, shape: tuple[int, int]) -> float:
    """Metres: a solid line (parking, median) shorter than ``min_solid_length_m`` that the view does not
    cut (no end within ``BORDER_PX`` of the BEV's edge) is a fragment, e.g. a network's stray blob (the
    evaluation counts lines from 2 m visible); one cut by the view is a real line leaving or entering it.
    Lane lines are dashed: one dash may be all there is. Everything else: ``min_line_length_m``."""
    if line.type in SOLID_TYPES:
        h, w = shape
        (pu, pv), (du, dv) = line.point_px.tolist(), line.direction_px.tolist()
        u_hi, v_hi = (w - 1) - BORDER_PX, (h - 1) - BORDER_PX
        # (the two ends of the extent, as endpoints_px() computes them, in Python floats)
        t0, t1 = float(line.t0), float(line.t1)
        u0, v0, u1, v1 = pu + t0 * du, pv + t0 * dv, pu + t1 * du, pv + t1 * dv
        if not (u0 < BORDER_PX or v0 < BORDER_PX or u0 > u_hi or v0 > v_hi
                or u1 < BORDER_PX or v1 < BORDER_PX or u1 > u_hi or v1 > v_hi):
            return max(cfg.min_line_length_m, cfg.min_solid_length_m)
    return cfg.min_line_length_m


def aisle_heading(lines: list[FittedLine], prior_rad: float | None = None,
                  cluster_deg: float = FittingConfig.aisle_cluster_deg) -> float:
    """The aisle angle (ego heading, rad, mod pi) of the given lines, weighted by their length
    (:func:`aisle_angle`); 0 (the ego heading) if none."""
    if not lines:
        return 0.0
    # ego heading of BEV direction (du, dv): atan2(-du, -dv)
    h = aisle_angle([ln.length_px for ln in lines],
                    [math.atan2(-du, -dv) for du, dv in (ln.direction_px.tolist() for ln in lines)], prior_rad, cluster_deg)
    return 0.0 if h is None else h


def painted_aisle_heading(lines: list[FittedLine], aisle_heading_rad: float | None = None,
                          cluster_deg: float = FittingConfig.aisle_cluster_deg) -> float:
    """The aisle angle (ego heading, rad, mod pi) that :func:`fit_painted` traversed the parking lines along, from
    its output ``lines``: the lane and median lines' (:func:`aisle_heading`, with the prior ``aisle_heading_rad``),
    without any the prior, else 0 (the ego heading)."""
    lm = [ln for ln in lines if ln.type in (LandmarkType.LANE, LandmarkType.MEDIAN)]
    if lm:
        return aisle_heading(lm, aisle_heading_rad, cluster_deg)
    return aisle_heading_rad if aisle_heading_rad is not None else 0.0


def fit_frame(masks: BevMasks, vehicles: VehicleBoxes, rig: Rig | None, spec: BevSpec,
              cfg: FittingConfig | None = None, aisle_heading_rad: float | None = None,
              cars_m: np.ndarray | None = None, cars_var_m2: np.ndarray | None = None,
              painted: list[FittedLine] | None = None) -> LineDetections:
    """All line landmarks of one frame. ``masks`` at ``spec``; ``vehicles`` in the rig's fisheye pixels
    (``rig`` None skips the vehicle boundary line); ``aisle_heading_rad``: prior aisle angle in this ego
    frame for the parking lines when no lane/median line is visible (see :func:`fit_painted`);
    ``cars_m``: the frame's parked cars (:func:`~linemark.fitting.boundary.vehicle_cars` of ``vehicles``)
    when the caller has them already, with ``cars_var_m2`` their variances (:func:`~linemark.fitting.boundary.parked_cars`:
    the boundary line's offset is then their inverse-variance weighted mean). ``painted``: the frame's
    :func:`fit_painted` lines when the caller has them already (the same masks, config and prior)."""
    cfg = cfg or FittingConfig()
    labels = masks.labels
    if labels.shape != spec.shape:
        raise ValueError(f"masks {labels.shape} do not match the BEV spec {spec.shape}")
    lines = list(painted) if painted is not None else fit_painted(labels, cfg, spec.m_per_px, aisle_heading_rad)
    if rig is None:
        segments = []
    elif cars_m is not None:      # (the boundary lines as plain floats: no FittedLine objects)
        segments = boundary_segments(cars_m, spec, rig.footprint.width_m / 2, cfg, cars_var_m2)
    else:
        lines.extend(fit_boundary(vehicles, rig, spec, cfg) if len(vehicles) else [])
        segments = []
    # lines with a non-finite value are dropped; the rest -> LineDetections (as to_detections)
    types, points, dirs, extents, scores = [], [], [], [], []

    def add(kind: int, p: tuple[float, float], d: tuple[float, float], t0: float, t1: float, score: float) -> None:
        if math.isfinite(p[0] + p[1] + d[0] + d[1] + t0 + t1):
            types.append(kind)
            points.append(p)
            dirs.append(d)
            extents.append((t0, t1))
            scores.append(score)

    for ln in lines:
        add(int(ln.type), tuple(ln.point_px.tolist()), tuple(ln.direction_px.tolist()), float(ln.t0), float(ln.t1),
            ln.score)
    for p, half, _ in segments:
        add(int(LandmarkType.VEHICLE_BOUNDARY), p, BOUNDARY_DIRECTION_PX, -half, half, 1.0)
    if not types:
        return LineDetections.empty()
    return detections_from_lines(types, points, dirs, extents, spec, score=scores)

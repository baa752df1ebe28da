"""Matching detected lines to ground-truth lines (the FD/MD rule, see ``docs/metrics.md``).

A detected line is **correct** when it is matched, one to one, to a ground-truth line of its type with

* mean lateral distance <= ``max_mean_dist_m`` (0.15 m) over their common extent: the distance from
  the ground-truth line to the detected (infinite) line, averaged over points sampled along the part of
  the ground-truth line that lies between the detection's two ends (projected on the ground truth), and
* angle difference <= ``max_angle_deg`` (3 deg),

and the common extent is at least ``min_overlap_m`` long. Matching is **one-to-one per landmark type and
frame**: among the pairs that meet the rule, an optimal assignment (Hungarian algorithm,
``scipy.optimize.linear_sum_assignment``) matches as many pairs as possible and, among those, minimises the
summed mean lateral distance; each ground-truth line is matched to at most one detection and each detection
to at most one ground-truth line. So a second detection of an already matched ground-truth line is a false
detection. A matched detection also *covers* every other ground-truth line it meets the rule for: a fitted
line over two collinear pieces (a line interrupted by a cross aisle) or over the two strokes of a double
line finds both, as the paper counts landmarks, not paint strokes. A ground-truth line is **eligible** (counts for MD) when at least
``min_visible_m`` (2 m) of it is visible in the BEV: inside the BEV rectangle and, for painted lines,
on pixels of its class in the ground-truth mask (so dash gaps and paint hidden under cars do not count).
Parking dividers (``role == "divider"``) are labelled but not landmarks: they are left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType
from linemark.structures import LineDetections


@dataclass(frozen=True)
class MatchRule:
    max_mean_dist_m: float = 0.15
    max_angle_deg: float = 3.0
    min_overlap_m: float = 0.5
    min_visible_m: float = 2.0
    sample_step_m: float = 0.1
    mask_radius_px: int = 2
    count_hidden_paint: bool = False   # True: paint behind a parked car (in the stitched BEV) counts as visible


@dataclass(frozen=True)
class GtSegment:
    """A ground-truth line reduced to the straight segment of its part inside the BEV (ego metres)."""

    instance_id: int
    type: LandmarkType
    p0: np.ndarray          # (2,) start (x, y)
    p1: np.ndarray          # (2,) end
    visible_m: float        # visible length (see module docstring)

    @property
    def direction(self) -> np.ndarray:
        d = self.p1 - self.p0
        return d / max(np.linalg.norm(d), 1e-12)

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))


def clip_polyline(points_m: np.ndarray, spec: BevSpec, step_m: float) -> np.ndarray:
    """(K, 2) polyline -> (S, 2) points sampled every ``step_m`` that lie inside the BEV rectangle."""
    pts = np.asarray(points_m, np.float64)
    seg = np.diff(pts, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    samples = [pts[:1]]
    for a, d, l in zip(pts[:-1], seg, lens, strict=True):
        n = max(int(np.ceil(l / step_m)), 1)
        samples.append(a + d * (np.arange(1, n + 1) / n)[:, None])
    s = np.concatenate(samples)
    x0, x1, y0, y1 = spec.extent_m
    inside = (s[:, 0] >= x0) & (s[:, 0] <= x1) & (s[:, 1] >= y0) & (s[:, 1] <= y1)
    return s[inside]


def class_hits(mask: np.ndarray, uv: np.ndarray, cls: int, radius_px: int) -> np.ndarray:
    """(N,) bool: the (H, W) class-id ``mask`` holds ``cls`` within ``radius_px`` (a square window) of each
    (N, 2) integer pixel (u, v); pixels are clipped to the image."""
    h, w = mask.shape
    hit = np.zeros(len(uv), bool)
    for dv in range(-radius_px, radius_px + 1):
        for du in range(-radius_px, radius_px + 1):
            u = np.clip(uv[:, 0] + du, 0, w - 1)
            v = np.clip(uv[:, 1] + dv, 0, h - 1)
            hit |= mask[v, u] == cls
    return hit


def gt_segments(gt_lines, bev_mask: np.ndarray | None, spec: BevSpec, rule: MatchRule = MatchRule()) -> list[GtSegment]:
    """Ground-truth lines (``GtLine``) of a frame -> their visible straight segments (dividers left out)."""
    out = []
    for ln in gt_lines:
        if getattr(ln, "role", "") == "divider":
            continue
        s = clip_polyline(ln.points_m, spec, rule.sample_step_m)
        if len(s) < 2:
            continue
        visible = len(s) * rule.sample_step_m
        mc = ln.type.mask_class
        if mc is not None and bev_mask is not None:
            hit = class_hits(bev_mask, np.rint(spec.ego_to_bev_px(s)).astype(int), int(mc), rule.mask_radius_px)
            visible = float(hit.sum()) * rule.sample_step_m
        out.append(GtSegment(ln.instance_id, ln.type, s[0].copy(), s[-1].copy(), visible))
    return out


def frame_segments(gt, spec: BevSpec, rule: MatchRule = MatchRule(), visibility=None) -> list[GtSegment]:
    """A frame's ground-truth segments as every scorer matches against them (``gt``: its ``GroundTruth``).

    With ``visibility`` (the rig's :class:`~linemark.data.visibility.PaintVisibility`) and
    ``rule.count_hidden_paint`` False, paint that the stitched BEV shows covered by a parked car (the dominant
    camera's ray meets the car first) is not part of a line's visible length, as the network's labels leave it
    out: a line seen only behind cars is not eligible. ``visibility`` None keeps every painted pixel."""
    mask = gt.bev_mask
    if visibility is not None and mask is not None and not rule.count_hidden_paint:
        mask = visibility.visible_mask(mask, gt.vehicles_3d)
    return gt_segments(gt.lines, mask, spec, rule)


def pair_errors(det_ends: np.ndarray, det_heading: float, gt: GtSegment, step_m: float) -> tuple[float, float, float]:
    """(mean lateral distance m, angle difference rad, common extent m) of one detection vs one GT segment."""
    g = gt.direction
    t_det = (det_ends - gt.p0) @ g
    lo, hi = max(t_det.min(), 0.0), min(t_det.max(), gt.length_m)
    overlap = hi - lo
    d_dir = np.array([np.cos(det_heading), np.sin(det_heading)])
    ang = abs(np.arctan2(g[0] * d_dir[1] - g[1] * d_dir[0], g @ d_dir))
    ang = min(ang, np.pi - ang)
    if overlap <= 0:
        return np.inf, ang, overlap
    t = np.linspace(lo, hi, max(int(overlap / step_m), 2))
    p = gt.p0 + t[:, None] * g
    rel = p - det_ends[0]
    dist = np.abs(rel[:, 0] * d_dir[1] - rel[:, 1] * d_dir[0])
    return float(dist.mean()), float(ang), float(overlap)


@dataclass(frozen=True)
class FrameMatch:
    """``det_gt`` (N,) index into ``gts`` of each detection's match (-1 = false detection);
    ``gt_det`` (G,) the reverse (-1 = missed); ``mean_dist_m`` / ``angle_rad`` (N,) of the matched pair."""

    gts: list[GtSegment]
    det_gt: np.ndarray
    gt_det: np.ndarray
    mean_dist_m: np.ndarray
    angle_rad: np.ndarray

    def eligible(self, rule: MatchRule = MatchRule()) -> np.ndarray:
        return np.array([g.visible_m >= rule.min_visible_m for g in self.gts], bool)


def match_frame(dets: LineDetections, gts: list[GtSegment], rule: MatchRule = MatchRule()) -> FrameMatch:
    """One-to-one matching of a frame's detections to its ground-truth segments, per landmark type.

    Candidate pairs: same type, common extent >= ``min_overlap_m``, mean lateral distance <=
    ``max_mean_dist_m`` and angle difference <= ``max_angle_deg``. Per type, the assignment maximises the
    number of matched candidate pairs and, among the assignments with that many, minimises the summed mean
    lateral distance (Hungarian algorithm; a non-candidate pair costs more than any set of candidates)."""
    n, g = len(dets), len(gts)
    dist = np.full((n, g), np.inf)
    ang = np.full((n, g), np.inf)
    gt_type = np.array([int(gt.type) for gt in gts], np.int64)
    for i in range(n):
        if not (np.isfinite(dets.heading_rad[i]) and np.all(np.isfinite(dets.extent_m[i]))):
            continue
        for j, gt in enumerate(gts):
            if gt_type[j] != int(dets.type[i]):
                continue
            d, a, ov = pair_errors(dets.extent_m[i], float(dets.heading_rad[i]), gt, rule.sample_step_m)
            if ov >= rule.min_overlap_m:
                dist[i, j], ang[i, j] = d, a
    ok = (dist <= rule.max_mean_dist_m) & (ang <= np.deg2rad(rule.max_angle_deg))
    det_gt = np.full(n, -1, np.int64)
    gt_det = np.full(g, -1, np.int64)
    for t in np.unique(dets.type[ok.any(axis=1)]) if n and g else []:
        rows = np.flatnonzero(dets.type == t)
        cols = np.flatnonzero(gt_type == int(t))
        sub_ok = ok[np.ix_(rows, cols)]
        # forbidden (non-candidate) pairs cost more than all candidate pairs together, so the optimum
        # first has the most candidate pairs, then the smallest summed distance
        forbidden = 1.0 + rule.max_mean_dist_m * (min(len(rows), len(cols)) + 1)
        cost = np.where(sub_ok, dist[np.ix_(rows, cols)], forbidden)
        r, c = linear_sum_assignment(cost)
        keep = sub_ok[r, c]
        det_gt[rows[r[keep]]] = cols[c[keep]]
        gt_det[cols[c[keep]]] = rows[r[keep]]
    # a matched detection also *covers* the other ground-truth lines it meets the rule for (the pieces of
    # one line interrupted by a cross aisle, the two strokes of a double line): those are found, not
    # missed. Detections stay one-to-one: a second detection of a ground-truth line is still false.
    for j in np.flatnonzero(gt_det < 0):
        cand = np.flatnonzero(ok[:, j] & (det_gt >= 0))
        if len(cand):
            gt_det[j] = cand[np.argmin(dist[cand, j])]
    matched = det_gt >= 0
    md = np.full(n, np.nan)
    ma = np.full(n, np.nan)
    md[matched] = dist[np.flatnonzero(matched), det_gt[matched]]
    ma[matched] = ang[np.flatnonzero(matched), det_gt[matched]]
    return FrameMatch(gts, det_gt, gt_det, md, ma)

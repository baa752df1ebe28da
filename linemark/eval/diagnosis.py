"""Why painted lines are missed or false: the evaluation's failure tally (``linemark eval``'s "Failures").

FD and MD say how often the pipeline fails; this says where the failure comes from, per painted type
(parking, lane, median), on the primary lines of the report (filtered unless ``--no-filter``):

* a **missed** ground-truth line (one the FD/MD rule counts: >= ``min_visible_m`` visible) is sampled
  every ``sample_step_m`` along its segment; a sample is *painted* when the perception's class mask holds
  the line's class within ``mask_radius_px`` (the rule's own radius). Coverage >= 0.7: ``painted`` (the
  mask has the line; fitting or filtering lost it), 0.3-0.7: ``partly painted``, < 0.3: ``not painted``
  (the perception did not see it). The nearest detection of its type that overlaps it >= ``min_overlap_m``
  is ``near`` when it is within twice the rule's distance and angle (a near miss), ``off`` when it is
  farther or more oblique but within ``NEAREST_LIMIT_M`` (1 m), and ``none`` otherwise (no detection of
  this line at all);
* every ground-truth line the rule counts is also binned by how far its centre lies to the side of the
  ego (``|y|`` < 3 m, 3-5 m, >= 5 m), found or missed, to show where the misses are;
* a **false** detection is ``near miss`` (a line of its type within twice the tolerances), ``other
  type`` (a line of another type within the tolerances: a class confusion), ``duplicate`` (a line of its
  type within the tolerances, taken by another detection or not counted) or ``nothing there``.

The stationary-vehicle **boundary** lines (virtual: no paint, no mask) are tallied by their lateral offset
instead. Each ground-truth boundary line the rule counts is compared with the detected boundary line on its
side of the ego (left y > 0, right y < 0) nearest to it; the offset is signed outward (+: farther from the
ego than the true line), measured at the true line's middle. Its histogram (``offset_cm``, 5 cm bins) gives
the median offset (a bias: e.g. key points placed short of the cars) and the share within the rule's
0.15 m. A missed line is ``no line on its side``, ``within 0.15 m`` (lost on the angle or the overlap),
``inward`` / ``outward 0.15-0.5 m`` (the key points' error) or ``> 0.5 m`` (another row of cars taken as the
nearest); a false boundary line is binned the same way against the true line on its side.

Counts only; no per-line records. Ego metres and BEV pixels as in :mod:`linemark.eval.matching`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from linemark.eval.matching import FrameMatch, GtSegment, MatchRule, class_hits, pair_errors
from linemark.geometry.bev import BevSpec
from linemark.landmarks import LandmarkType
from linemark.structures import LineDetections

PAINTED = (LandmarkType.PARKING, LandmarkType.LANE, LandmarkType.MEDIAN)
COVERAGE_BANDS = ((0.7, "painted"), (0.3, "partly painted"), (0.0, "not painted"))
LATERAL_BANDS_M = ((0.0, 3.0, "|y| < 3 m"), (3.0, 5.0, "3-5 m"), (5.0, np.inf, ">= 5 m"))
NEAR_FACTOR = 2.0  # a "near miss": within this many times the rule's distance and angle
NEAREST_LIMIT_M = 1.0  # a detection farther than this (mean lateral distance) is another line, not this one's
BOUNDARY_ROW_M = 0.5   # a boundary line farther off than this runs along another row of cars
OFFSET_BIN_CM = 5


@dataclass
class FailureTally:
    """Counts over frames, per painted type slug: ``missed[type][(coverage band, nearest)]``,
    ``lateral[type][(band, "found" | "missed")]``, ``false[type][category]``."""

    missed: dict[str, dict[str, int]] = field(default_factory=lambda: {t.slug: {} for t in PAINTED})
    lateral: dict[str, dict[str, int]] = field(default_factory=lambda: {t.slug: {} for t in PAINTED})
    false: dict[str, dict[str, int]] = field(default_factory=lambda: {t.slug: {} for t in PAINTED})
    # boundary lines: "missed", "false" categories and "offset_cm" (bin start, cm, as a string -> count)
    boundary: dict[str, dict[str, int]] = field(default_factory=lambda: {"missed": {}, "false": {}, "offset_cm": {}})

    def merge(self, other: FailureTally) -> None:
        for mine, theirs in ((self.missed, other.missed), (self.lateral, other.lateral), (self.false, other.false),
                             (self.boundary, other.boundary)):
            for t, d in theirs.items():
                for k, n in d.items():
                    mine.setdefault(t, {})[k] = mine.setdefault(t, {}).get(k, 0) + n

    def to_json(self) -> dict:
        return {"missed": self.missed, "lateral": self.lateral, "false": self.false, "boundary": self.boundary}


def _bump(d: dict[str, int], key: str) -> None:
    d[key] = d.get(key, 0) + 1


def segment_coverage(labels: np.ndarray, gts: list[GtSegment], spec: BevSpec, rule: MatchRule) -> np.ndarray:
    """(G,) the fraction of each painted ground-truth segment (sampled every ``rule.sample_step_m``) where
    the (H, W) class-id mask ``labels`` holds the segment's class within ``rule.mask_radius_px``; NaN for
    the other types. Depends on the mask and the ground truth only, so a perceive shard computes it."""
    out = np.full(len(gts), np.nan)
    for j, gt in enumerate(gts):
        if gt.type not in PAINTED:
            continue
        n = max(int(gt.length_m / rule.sample_step_m), 2)
        s = gt.p0 + np.linspace(0.0, 1.0, n)[:, None] * (gt.p1 - gt.p0)
        uv = np.rint(spec.ego_to_bev_px(s)).astype(int)
        out[j] = float(class_hits(labels, uv, int(gt.type.mask_class), rule.mask_radius_px).mean())
    return out


def _nearest(dets: LineDetections, idx, gt: GtSegment, rule: MatchRule) -> tuple[float, float] | None:
    """(mean distance m, angle deg) of the detection among ``idx`` nearest to ``gt`` that overlaps it."""
    best = None
    for i in idx:
        if not (np.isfinite(dets.heading_rad[i]) and np.all(np.isfinite(dets.extent_m[i]))):
            continue
        d, a, ov = pair_errors(dets.extent_m[i], float(dets.heading_rad[i]), gt, rule.sample_step_m)
        if ov >= rule.min_overlap_m and (best is None or d < best[0]):
            best = (d, float(np.rad2deg(a)))
    return best


def _within(e: tuple[float, float] | None, rule: MatchRule, factor: float = 1.0) -> bool:
    return e is not None and e[0] <= factor * rule.max_mean_dist_m and e[1] <= factor * rule.max_angle_deg


def tally_frame(tally: FailureTally, coverage: np.ndarray | None, dets: LineDetections, match: FrameMatch,
                rule: MatchRule) -> None:
    """Add one frame: ``coverage`` (G,) :func:`segment_coverage` of ``match.gts`` (None: not known),
    ``dets`` the scored lines and ``match`` their :func:`~linemark.eval.matching.match_frame` result."""
    gts = match.gts
    eligible = match.eligible(rule)
    for t in PAINTED:
        slug = t.slug
        same = np.flatnonzero(dets.type == int(t))
        for j, g in enumerate(gts):
            if g.type != t or not eligible[j]:
                continue
            c = (g.p0 + g.p1) / 2
            band = next(name for lo, hi, name in LATERAL_BANDS_M if lo <= abs(float(c[1])) < hi)
            found = match.gt_det[j] >= 0
            _bump(tally.lateral[slug], f"{band}, {'found' if found else 'missed'}")
            if found:
                continue
            cov = float(coverage[j]) if coverage is not None else float("nan")
            cband = "coverage unknown" if not np.isfinite(cov) else next(n for lo, n in COVERAGE_BANDS if cov >= lo)
            near = _nearest(dets, same, g, rule)
            nearest = ("none" if near is None or near[0] > NEAREST_LIMIT_M else
                       "near" if _within(near, rule, NEAR_FACTOR) else "off")
            _bump(tally.missed[slug], f"{cband}, nearest detection {nearest}")
        for i in same[match.det_gt[same] < 0]:
            errs = [(g, _nearest(dets, [i], g, rule)) for g in gts]
            if any(g.type == t and _within(e, rule) for g, e in errs):
                cat = "duplicate"
            elif any(g.type == t and _within(e, rule, NEAR_FACTOR) for g, e in errs):
                cat = "near miss"
            elif any(g.type != t and _within(e, rule) for g, e in errs):
                cat = "other type"
            else:
                cat = "nothing there"
            _bump(tally.false[slug], cat)
    tally_boundary(tally, dets, match, rule)


def _outward_offset(dets: LineDetections, i: int, gt: GtSegment) -> float:
    """Metres: the detected line ``i`` at the middle of ``gt`` minus ``gt``, across the ego's heading, signed
    by ``gt``'s side (+: outward)."""
    mid = (gt.p0 + gt.p1) / 2
    (cx, cy), h = dets.center_m[i], float(dets.heading_rad[i])
    y = cy + np.tan(h) * (mid[0] - cx) if abs(np.cos(h)) > 1e-6 else np.inf
    return float(np.sign(mid[1]) * (y - mid[1]))


def _offset_category(off: float | None, rule: MatchRule) -> str:
    if off is None:
        return "no line on its side"
    if abs(off) <= rule.max_mean_dist_m:
        return f"within {rule.max_mean_dist_m:g} m"
    way = "outward" if off > 0 else "inward"
    return f"{way} > {BOUNDARY_ROW_M:g} m (another row)" if abs(off) > BOUNDARY_ROW_M \
        else f"{way} {rule.max_mean_dist_m:g}-{BOUNDARY_ROW_M:g} m"


def tally_boundary(tally: FailureTally, dets: LineDetections, match: FrameMatch, rule: MatchRule) -> None:
    """Add one frame's boundary lines (see the module docstring)."""
    b = int(LandmarkType.VEHICLE_BOUNDARY)
    gts, eligible = match.gts, match.eligible(rule)
    ok = (dets.type == b) & np.isfinite(dets.heading_rad) & np.all(np.isfinite(dets.center_m), axis=1)
    det_idx = np.flatnonzero(ok)
    det_side = np.sign(dets.center_m[det_idx, 1])
    true_lines = [(j, g) for j, g in enumerate(gts) if g.type == LandmarkType.VEHICLE_BOUNDARY]

    def side(g: GtSegment) -> float:
        return float(np.sign((g.p0[1] + g.p1[1]) / 2))

    for j, g in true_lines:
        if not eligible[j]:
            continue
        offs = [_outward_offset(dets, int(i), g) for i in det_idx[det_side == side(g)]]
        off = min(offs, key=abs) if offs else None
        if off is not None and np.isfinite(off):
            _bump(tally.boundary["offset_cm"], str(int(np.floor(off * 100 / OFFSET_BIN_CM)) * OFFSET_BIN_CM))
        if match.gt_det[j] < 0:
            _bump(tally.boundary["missed"], _offset_category(off, rule))
    for i, s in zip(det_idx.tolist(), det_side.tolist(), strict=True):
        if match.det_gt[i] >= 0:
            continue
        offs = [_outward_offset(dets, i, g) for _, g in true_lines if side(g) == s]
        cat = _offset_category(min(offs, key=abs) if offs else None, rule)
        _bump(tally.boundary["false"], "no true line on its side" if cat == "no line on its side" else cat)


def offset_summary(hist: dict[str, int], rule: MatchRule | None = None) -> dict[str, float] | None:
    """Median (m, from the 5 cm bins' centres) and the share within ``rule.max_mean_dist_m`` of the
    boundary offsets histogram ``hist``; None when empty."""
    if not hist:
        return None
    rule = rule or MatchRule()
    lo = np.array(sorted(int(k) for k in hist), float)
    n = np.array([hist[str(int(k))] for k in lo], float)
    centre = (lo + OFFSET_BIN_CM / 2) / 100
    cum = np.cumsum(n)
    median = float(centre[np.searchsorted(cum, cum[-1] / 2)])
    within = float(n[np.abs(centre) <= rule.max_mean_dist_m].sum() / cum[-1])
    return {"median_m": median, "within_share": within, "n": int(cum[-1])}


def format_tally(d: dict) -> list[str]:
    """Report lines of :meth:`FailureTally.to_json`'s dict (types with nothing to say are left out)."""
    out = []
    for slug in d["missed"]:
        missed, lateral, false = d["missed"][slug], d["lateral"][slug], d["false"][slug]
        if not (missed or false):
            continue
        out.append(f"  {slug}:")
        if missed:
            out.append(f"    missed {sum(missed.values())}: " + "; ".join(f"{k} {n}" for k, n in sorted(missed.items(), key=lambda kv: -kv[1])))
        if lateral:
            out.append("    found / missed by the line's distance to the side: " + "; ".join(
                f"{name} {lateral.get(name + ', found', 0)} / {lateral.get(name + ', missed', 0)}"
                for _, _, name in LATERAL_BANDS_M))
        if false:
            out.append(f"    false {sum(false.values())}: " + "; ".join(f"{k} {n}" for k, n in sorted(false.items(), key=lambda kv: -kv[1])))
    bd = d.get("boundary") or {}
    summary = offset_summary(bd.get("offset_cm") or {})
    if bd.get("missed") or bd.get("false") or summary:
        out.append("  vehicle_boundary (offset of the line on each side from the true one, + outward):")
        if summary:
            out.append(f"    offset median {summary['median_m']:+.3f} m, within 0.15 m in "
                       f"{100 * summary['within_share']:.0f} % of {summary['n']} true lines with a line on their side")
        for key in ("missed", "false"):
            if bd.get(key):
                out.append(f"    {key} {sum(bd[key].values())}: " + "; ".join(
                    f"{k} {n}" for k, n in sorted(bd[key].items(), key=lambda kv: -kv[1])))
    return out

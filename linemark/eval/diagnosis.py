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


@dataclass
class FailureTally:
    """Counts over frames, per painted type slug: ``missed[type][(coverage band, nearest)]``,
    ``lateral[type][(band, "found" | "missed")]``, ``false[type][category]``."""

    missed: dict[str, dict[str, int]] = field(default_factory=lambda: {t.slug: {} for t in PAINTED})
    lateral: dict[str, dict[str, int]] = field(default_factory=lambda: {t.slug: {} for t in PAINTED})
    false: dict[str, dict[str, int]] = field(default_factory=lambda: {t.slug: {} for t in PAINTED})

    def merge(self, other: FailureTally) -> None:
        for mine, theirs in ((self.missed, other.missed), (self.lateral, other.lateral), (self.false, other.false)):
            for t, d in theirs.items():
                for k, n in d.items():
                    mine.setdefault(t, {})[k] = mine.setdefault(t, {}).get(k, 0) + n

    def to_json(self) -> dict:
        return {"missed": self.missed, "lateral": self.lateral, "false": self.false}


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
    return out

"""Per-frame scores the timeline jumps by and the Compare curves plot.

For every frame of a run: the largest sigma of its filtered lines, the number of rejected lines,
and the line-parameter errors against ground truth, ``dC0`` and ``dC1`` (the library's definitions in
``linemark.eval.metrics.pair_param_errors``), averaged over the accepted lines matched to a
ground-truth line (``linemark.eval.matching``).
"""

from __future__ import annotations

import numpy as np

from linemark.geometry.bev import BevSpec

MAX_GT_SLOPE = 3.0  # GT lines steeper than this in u(v) (i.e. across the car) are not matched


def gt_line_params(points_m: np.ndarray, spec: BevSpec) -> tuple[float, float] | None:
    """(slope_px_per_px, intercept_px) of a GT polyline in the fit's u = a (v - ego_v) + c form."""
    px = spec.ego_to_bev_px(np.asarray(points_m, float))
    u, v = px[:, 0], px[:, 1]
    if np.ptp(v) < 1e-6:
        return None
    A = np.stack([v - spec.ego_v, np.ones_like(v)], axis=1)
    (a, c), *_ = np.linalg.lstsq(A, u, rcond=None)
    if abs(a) > MAX_GT_SLOPE:
        return None
    return float(a), float(c)


def gt_segments_of(gt, spec: BevSpec, visibility=None):
    """The frame's ground-truth segments as ``linemark.eval`` matches against (None without the
    library's matching; ``visibility``: the sequence's ``PaintVisibility``, so that paint behind parked cars
    is not visible, as in ``linemark eval``). They depend on the frame only: callers cache them per frame
    (both runs and every re-run score against the same ones)."""
    try:
        from linemark.eval.matching import frame_segments
    except ImportError:
        return None
    return frame_segments(gt, spec, visibility=visibility)


def frame_errors(filtered, gt, spec: BevSpec, segments=None) -> tuple[float, float]:
    """(mean dC0 = |slope error|, mean dC1 = |intercept error| px) of the accepted ``filtered`` lines against ``gt`` (NaN, NaN if nothing matches),
    with the library's matching and parameter errors (``linemark.eval``) when present. ``segments``:
    :func:`gt_segments_of` of this frame, if the caller has them already."""
    if gt is None or filtered is None or not len(filtered):
        return float("nan"), float("nan")
    try:
        from linemark.eval.matching import match_frame
        from linemark.eval.metrics import pair_param_errors
    except ImportError:
        return _own_errors(filtered, gt, spec)
    dets = filtered[filtered.accepted]
    if not len(dets):
        return float("nan"), float("nan")
    match = match_frame(dets, segments if segments is not None else gt_segments_of(gt, spec))
    errs = pair_param_errors(dets, match, spec)
    if not errs:
        return float("nan"), float("nan")
    e = np.asarray([(d0, d1) for _, _, d0, d1 in errs], float)
    return float(e[:, 0].mean()), float(e[:, 1].mean())


def _own_errors(filtered, gt, spec: BevSpec) -> tuple[float, float]:
    """Fallback without ``linemark.eval``: nearest-intercept match in the fit's u(v) parameters."""
    gts: dict[int, list[tuple[float, float]]] = {}
    for ln in getattr(gt, "lines", []) or []:
        p = gt_line_params(ln.points_m, spec)
        if p is not None:
            gts.setdefault(int(ln.type), []).append(p)
    d0, d1 = [], []
    for k in range(len(filtered)):
        if not filtered.accepted[k]:
            continue
        cands = gts.get(int(filtered.type[k]))
        if not cands:
            continue
        a, c = float(filtered.slope_px_per_px[k]), float(filtered.intercept_px[k])
        ga, gc = min(cands, key=lambda g: abs(g[1] - c))
        d0.append(abs(ga - a))  # dC0: slope
        d1.append(abs(gc - c))  # dC1: intercept
    if not d0:
        return float("nan"), float("nan")
    return float(np.mean(d0)), float(np.mean(d1))


def run_metrics(results, gts, spec: BevSpec, n: int, out: dict[str, np.ndarray] | None = None,
                segments=None) -> dict[str, np.ndarray]:
    """Arrays of length ``n`` (NaN where not computed): sigma, rejected, dC0, dC1 and gt_error (= dC1,
    the intercept error in BEV px, what the timeline's "GT error" jumps by). ``out``: arrays to fill
    in place (incremental updates: pass only the new results); ``segments``: frame -> its cached
    :func:`gt_segments_of` (None: computed here)."""
    if out is None:
        out = {k: np.full(n, np.nan) for k in ("sigma", "rejected", "gt_error", "dC0", "dC1")}
    for r in results:
        i = r.index
        out["sigma"][i] = r.max_sigma
        out["rejected"][i] = r.num_rejected
        g = gts(i)
        seg = segments(i) if (segments is not None and g is not None and len(r.filtered_lines)) else None
        e0, e1 = frame_errors(r.filtered_lines, g, spec, seg)
        out["dC0"][i], out["dC1"][i] = e0, e1
        out["gt_error"][i] = e1
    return out

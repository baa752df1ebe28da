"""Evaluate sequences end to end and report like the paper: Table 1 (FD/MD per landmark type), the
Fig. 11 comparison (dC0/dC1 with and without filtering), vehicle AP/AR at IoU 0.7 and segmentation IoU.

One pipeline pass gives both the raw fits and the filtered lines (filtering does not feed back into
fitting), so the with/without-filtering comparison is made on identical perception outputs.
JSON layout: ``docs/metrics.md``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from linemark.errors import ConfigError, LineMarkError
from linemark.eval.bootstrap import BLOCK_FRAMES, DRAWS, LEVEL, p95_reduction_interval, rate_intervals
from linemark.eval.curves import error_stats
from linemark.eval.diagnosis import FailureTally, format_tally, segment_coverage, tally_frame
from linemark.eval.headroom import ALL_TYPES, PAINTED, headroom
from linemark.eval.matching import MatchRule, frame_segments, match_frame
from linemark.eval.metrics import BoxScorer, LineScorer, SegScorer, camera_heights
from linemark.eval.motion import TURN_RATE_DEG_S, TURN_WINDOW_S, turning_frames, yaw_of
from linemark.landmarks import LandmarkType
from linemark.results import STAGES

EVAL_FORMAT = "linemark.eval"
EVAL_VERSION = 1


class NoGroundTruthError(LineMarkError):
    """The sequence has no ground truth, so it cannot be scored."""


@dataclass
class SequenceEval:
    """Accumulated scores of one sequence (or several, merged)."""

    names: list[str]
    perception: str
    filtering: bool
    frames: int = 0
    raw: LineScorer | None = None
    filtered: LineScorer | None = None
    boxes: BoxScorer = field(default_factory=BoxScorer)
    seg: SegScorer = field(default_factory=SegScorer)
    stage_ms: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in STAGES})
    failures: FailureTally = field(default_factory=FailureTally)   # of the primary lines (diagnosis.py)
    turning: dict[int, bool] = field(default_factory=dict)   # frame index -> the ego is turning (motion.py)
    # with a perception cache (evaluate_sequence's perception_cache): frames read from it and frames inferred and
    # written to it; None without one. Not part of the report: a cached and an uncached run score alike.
    cache_reads: tuple[int, int] | None = None

    def set_motion(self, motion: list[tuple[int, float, float]]) -> None:
        """``turning`` from the scored frames' (index, timestamp s, yaw rad; NaN: no pose) in frame order
        (:func:`~linemark.eval.motion.turning_frames`). Timestamps that do not increase leave it empty: the
        report then has no split by motion (a report, not a reason to fail the evaluation)."""
        if not motion:
            self.turning = {}
            return
        idx, ts, yaw = zip(*motion, strict=True)
        try:
            self.turning = dict(zip(idx, turning_frames(ts, yaw).tolist(), strict=True))
        except ValueError:
            self.turning = {}

    def score_lines(self, index: int, raw, filtered, segs, coverage, rule: MatchRule) -> None:
        """Score one frame's raw and (if filtering) filtered lines against its ground-truth segments, and
        tally the primary lines' failures (``coverage``: :func:`~linemark.eval.diagnosis.segment_coverage`)."""
        m_raw = match_frame(raw, segs, rule)
        self.raw.add(index, raw, m_raw)
        primary, m = raw, m_raw
        if self.filtered is not None:
            m = match_frame(filtered, segs, rule)
            self.filtered.add(index, filtered, m)
            primary = filtered
        tally_frame(self.failures, coverage, primary, m, rule)


def evaluate_sequence(seq, config=None, perception: str = "gt", seed: int = 0, frames: list[int] | None = None,
                      progress: bool = True, rule: MatchRule | None = None, runtime=None,
                      calibrated_masks: bool = False, perception_cache: str | Path | None = None,
                      refiner="auto") -> SequenceEval:
    """Run the pipeline over an opened ``Sequence`` (or a path) and score every frame. ``calibrated_masks``:
    with ``runtime``, fit on its calibrated labels instead of the plain argmax (:class:`NetPerception`).
    ``perception_cache`` (a folder; perception ``net`` only): the network's outputs per frame are read from it where
    an earlier run left them, and written to it otherwise (:mod:`linemark.net.frame_cache`). ``refiner``: the
    network's key-point refiner (:class:`~linemark.pipeline.NetPerception`; the cache keeps the unrefined outputs)."""
    rule = rule or MatchRule()
    from linemark.data.sequence import Sequence
    from linemark.data.visibility import PaintVisibility
    from linemark.pipeline import NetPerception, Pipeline, PipelineConfig, make_perception, run_sequence

    if not hasattr(seq, "rig"):
        seq = Sequence.open(seq)
    if not seq.has_ground_truth:
        raise NoGroundTruthError(f"{seq.root}: no ground truth (sequence.json field 'has_ground_truth' is false), "
                                 f"cannot score it; 'linemark run' still processes it")
    config = config or PipelineConfig()
    if perception != "net":
        config = dataclasses.replace(config, stitch=False)
    perc = NetPerception(runtime, config.score_threshold, calibrated_masks, refiner=refiner) \
        if (perception == "net" and runtime is not None) \
        else make_perception(perception, seed=seed, score_threshold=config.score_threshold, refiner=refiner)
    if perception_cache is not None:
        if perception != "net":
            raise ConfigError(f"--perception-cache: field 'perception' is {perception!r}; only the network's outputs "
                              "are cached (ground truth is read from the sequence)")
        from linemark.net.frame_cache import CachedNetPerception
        perc = CachedNetPerception(perc, perception_cache, seq)
    pipe = Pipeline(seq.rig, seq.bev_spec, config, perc)
    # the pipeline's own stitcher (built once, shared with its stitch stage) gives the dominant camera per pixel
    visibility = None if rule.count_hidden_paint else PaintVisibility(seq.rig, seq.bev_spec, pipe.stitcher)
    ev = SequenceEval([seq.name], perception, config.filtering)
    ev.raw = LineScorer(seq.bev_spec, rule)
    ev.filtered = LineScorer(seq.bev_spec, rule) if config.filtering else None
    motion = []       # (frame index, timestamp s, yaw rad) of the scored frames: which are turning
    for res in run_sequence(pipe, seq, frames, progress=progress, desc=f"eval {seq.name}"):
        gt = res.gt
        if gt is None:
            continue
        segs = frame_segments(gt, seq.bev_spec, rule, visibility)
        ev.score_lines(res.index, res.raw_lines, res.filtered_lines, segs,
                       segment_coverage(res.masks.labels, segs, seq.bev_spec, rule), rule)
        ev.boxes.add_boxes(res.vehicles, gt.vehicles_2d, gt.occlusion, camera_heights(seq.rig, gt.vehicles_2d.camera))
        ev.seg.add(res.masks.labels, gt.bev_mask)
        for k in STAGES:
            ev.stage_ms[k].append(res.stage_ms.get(k, 0.0))
        ev.frames += 1
        motion.append((res.index, res.timestamp_s, yaw_of(res.T_world_ego)))
    ev.set_motion(motion)
    if perception_cache is not None:
        ev.cache_reads = (perc.hits, perc.misses)
    return ev


def merge(evals: list[SequenceEval]) -> SequenceEval:
    """Merge several sequences' scores (counts add; error rows get frame offsets so they stay apart)."""
    first = evals[0]
    out = SequenceEval(sum((e.names for e in evals), []), first.perception, first.filtering)
    out.raw = LineScorer(first.raw.spec, first.raw.rule)
    out.filtered = LineScorer(first.raw.spec, first.raw.rule) if first.filtered is not None else None
    offset = 0
    for e in evals:
        for dst, src in ((out.raw, e.raw), (out.filtered, e.filtered)):
            if dst is None or src is None:
                continue
            for t in LandmarkType:
                for f in dataclasses.fields(src.counts[t]):
                    setattr(dst.counts[t], f.name, getattr(dst.counts[t], f.name) + getattr(src.counts[t], f.name))
            dst.errors += [(fr + offset, *rest) for fr, *rest in src.errors]
            dst.frame_counts += [(fr + offset, *rest) for fr, *rest in src.frame_counts]
            dst.signed += src.signed
        out.boxes.merge(e.boxes)
        out.failures.merge(e.failures)
        out.seg.confusion += e.seg.confusion
        out.turning.update({fr + offset: v for fr, v in e.turning.items()})
        for k in STAGES:
            out.stage_ms[k] += e.stage_ms[k]
        out.frames += e.frames
        if e.cache_reads is not None:
            out.cache_reads = tuple(a + b for a, b in zip(out.cache_reads or (0, 0), e.cache_reads, strict=True))
        offset += max(e.frames, int(max((r[0] for r in e.raw.errors), default=-1)) + 1, max(e.turning, default=-1) + 1)
    return out


def _errors_json(scorer: LineScorer) -> dict:
    e = scorer.error_array()
    out = {"all": {"dC0": error_stats(e[:, 3]), "dC1": error_stats(e[:, 4])}}
    for t in LandmarkType:
        sel = e[:, 1] == int(t)
        out[t.slug] = {"dC0": error_stats(e[sel, 3]), "dC1": error_stats(e[sel, 4])}
    return out


def _common_pairs(raw: LineScorer, filt: LineScorer, turning: dict[int, bool] | None = None) -> dict:
    """dC0/dC1 stats on the (frame, ground-truth line) pairs matched both without and with filtering:
    the same lines in the same frames (filtering also keeps lines the raw fits miss, which would
    otherwise enter only one side of the comparison). ``turning`` (frame -> bool, :mod:`linemark.eval.motion`):
    the same stats of the straight and the turning frames' pairs (``by_motion``), all lines and painted."""
    def best(errors):
        d: dict[tuple[int, int, int], tuple[float, float]] = {}
        for fr, t, gid, d0, d1 in errors:
            k = (int(fr), int(gid), int(t))
            d[k] = min(d.get(k, (np.inf, np.inf)), (d0, d1), key=lambda x: x[1])
        return d
    a, b = best(raw.errors), best(filt.errors)
    keys = sorted(set(a) & set(b))

    def stats(sel_keys):
        ra = np.array([a[k] for k in sel_keys]).reshape(-1, 2)
        rb = np.array([b[k] for k in sel_keys]).reshape(-1, 2)
        o = {"raw": {"dC0": error_stats(ra[:, 0]), "dC1": error_stats(ra[:, 1])},
             "filtered": {"dC0": error_stats(rb[:, 0]), "dC1": error_stats(rb[:, 1])}}
        o["p95_reduction_pct"] = _reduction({"all": o["raw"]}, {"all": o["filtered"]})
        return o

    def interval(sel_keys):
        return p95_reduction_interval([k[0] for k in sel_keys], [a[k] for k in sel_keys], [b[k] for k in sel_keys])

    out = stats(keys)
    out["per_type"] = {t.slug: stats([k for k in keys if k[2] == int(t)]) for t in LandmarkType}
    painted = [k for k in keys if k[2] in PAINTED]
    out["painted"] = stats(painted)
    # how sure MS3's figures are (linemark/eval/bootstrap.py): the pairs resampled by blocks of frames
    out["p95_reduction_interval"] = interval(keys)
    out["painted"]["p95_reduction_interval"] = interval(painted)
    if turning:
        out["by_motion"] = {"turn_rate_deg_s": TURN_RATE_DEG_S, "turn_window_s": TURN_WINDOW_S,
                            "turning_frames": int(sum(turning.values())), "frames": len(turning)}
        for name, flag in (("straight", False), ("turning", True)):
            sel = [k for k in keys if turning.get(k[0], False) == flag]
            out["by_motion"][name] = {"all": stats(sel), "painted": stats([k for k in sel if k[2] in PAINTED])}
    return out


def _reduction(raw: dict, filt: dict) -> dict:
    def red(a, b):
        return None if a is None or b is None or a == 0 else round(100.0 * (a - b) / a, 2)
    return {k: red(raw["all"][k]["p95"], filt["all"][k]["p95"]) for k in ("dC0", "dC1")}


def report_json(ev: SequenceEval) -> dict:
    """The evaluation as a JSON-ready dict (``lines`` = the primary result: filtered unless --no-filter)."""
    primary = ev.filtered if ev.filtered is not None else ev.raw
    ap, ar = ev.boxes.ap_ar()
    d = {
        "format": EVAL_FORMAT, "version": EVAL_VERSION,
        "sequences": ev.names, "frames": ev.frames, "perception": ev.perception, "filtering": ev.filtering,
        "match_rule": dataclasses.asdict(primary.rule),
        "lines": {t.slug: primary.counts[t].to_json() for t in LandmarkType},
        "lines_raw": {t.slug: ev.raw.counts[t].to_json() for t in LandmarkType},
        "errors_raw": _errors_json(ev.raw),
        "vehicles": {"ap_iou0.7": ap, "ar_iou0.7": ar, "gt_boxes": ev.boxes.num_gt, "detections": len(ev.boxes.scores)},
        "segmentation_iou": ev.seg.iou(),
        "stage_ms_mean": {k: float(np.mean(v)) if v else 0.0 for k, v in ev.stage_ms.items()},
        "failures": ev.failures.to_json(),
        "filter_headroom": {"painted": headroom(ev.raw, PAINTED), "all": headroom(ev.raw, ALL_TYPES)},
    }
    # how sure the primary figures are (a block bootstrap over the frames, linemark/eval/bootstrap.py), and the
    # per-frame counts behind them (python -m linemark.eval.compare pairs two runs' counts)
    d["lines_interval"] = {"level": LEVEL, "block_frames": BLOCK_FRAMES, "draws": DRAWS,
                           **rate_intervals(primary.frame_counts)}
    d["frame_counts"] = {"columns": ["frame"] + [f"{t.slug}.{c}" for t in LandmarkType
                                                 for c in ("detections", "false", "gt_lines", "missed")],
                         "raw": [list(r) for r in ev.raw.frame_counts]}
    if ev.filtered is not None:
        d["frame_counts"]["filtered"] = [list(r) for r in ev.filtered.frame_counts]
        d["lines_filtered"] = {t.slug: ev.filtered.counts[t].to_json() for t in LandmarkType}
        d["errors_filtered"] = _errors_json(ev.filtered)
        d["p95_reduction_pct"] = _reduction(d["errors_raw"], d["errors_filtered"])
        d["errors_common"] = _common_pairs(ev.raw, ev.filtered, ev.turning)
    return d


def _f(x) -> str:
    return "-" if x is None else f"{x:.4f}"


def _pct(x) -> str:
    return "   -  " if x is None else f"{x:6.2f}"


def format_report(d: dict) -> str:
    """Human-readable tables of :func:`report_json`'s dict."""
    lines = [f"sequences: {', '.join(d['sequences'])}  frames: {d['frames']}  perception: {d['perception']}  "
             f"filtering: {'on' if d['filtering'] else 'off'}", "",
             "Table 1  line landmarks" + ("  (raw fits | filtered)" if "lines_filtered" in d else ""),
             f"  {'type':18s} {'FD %':>6s} {'MD %':>6s}  {'det':>6s} {'false':>6s} {'gt':>6s} {'missed':>6s}"]
    for t in LandmarkType:
        for label, key in (("raw", "lines_raw"), ("filtered", "lines_filtered")):
            if key not in d:
                continue
            c = d[key][t.slug]
            lines.append(f"  {t.slug + ' ' + label:18s} {_pct(c['fd_pct'])} {_pct(c['md_pct'])}  {c['detections']:6d} "
                         f"{c['false_detections']:6d} {c['gt_lines']:6d} {c['missed']:6d}")
    iv = d.get("lines_interval")
    if iv:
        def rng(x):
            return "-" if x is None else f"{x[0]:.1f}-{x[1]:.1f}"
        lines.append(f"  {100 * iv['level']:.0f} % intervals ({'filtered' if 'lines_filtered' in d else 'raw'}; block "
                     f"bootstrap, {iv['block_frames']}-frame blocks): "
                     + "  ".join(f"{t.slug} {rng(iv[t.slug]['fd_pct'])} / {rng(iv[t.slug]['md_pct'])}"
                                 for t in LandmarkType if d["lines"][t.slug]["detections"] or d["lines"][t.slug]["gt_lines"]))
    lines += ["", "Fig. 11  slope error dC0 (px/px) and intercept error dC1 (px), all matched lines"]
    for label, key in (("raw", "errors_raw"), ("filtered", "errors_filtered")):
        if key in d:
            for k in ("dC0", "dC1"):
                s = d[key]["all"][k]
                if s["n"]:
                    lines.append(f"  {label:9s} {k}: mean {s['mean']:.4f}  p95 {s['p95']:.4f}  max {s['max']:.4f}  (n={s['n']})")
    if "p95_reduction_pct" in d:
        r = d["p95_reduction_pct"]
        lines.append(f"  p95 reduction with filtering: dC0 {r['dC0']}%  dC1 {r['dC1']}%  (all matched lines)")
        c = d["errors_common"]
        rc = c["p95_reduction_pct"]
        lines.append(f"  on the {c['raw']['dC0']['n']} (frame, line) pairs matched both ways: p95 dC0 "
                     f"{_f(c['raw']['dC0']['p95'])} -> {_f(c['filtered']['dC0']['p95'])}, dC1 {_f(c['raw']['dC1']['p95'])} -> "
                     f"{_f(c['filtered']['dC1']['p95'])}: reduction dC0 {rc['dC0']}%  dC1 {rc['dC1']}%")
        for name, cc in (("all lines", c), ("painted lines", c["painted"])):
            ri = cc.get("p95_reduction_interval")
            if ri and (ri["dC0"] or ri["dC1"]):
                lines.append(f"    {name}: 90 % interval of the reduction (block bootstrap over the frames) dC0 "
                             + " / dC1 ".join("-" if ri[k] is None else f"{ri[k][0]:.1f} to {ri[k][1]:.1f} %"
                                              for k in ("dC0", "dC1")))
        for name, cc in [("painted lines", c["painted"])] + [(t, v) for t, v in c["per_type"].items()]:
            if cc["raw"]["dC0"]["n"]:
                r2 = cc["p95_reduction_pct"]
                lines.append(f"    {name:17s} n={cc['raw']['dC0']['n']:5d}  p95 reduction dC0 {r2['dC0']}%  dC1 {r2['dC1']}%")
        bm = c.get("by_motion")
        if bm:
            lines.append(f"  by the ego's motion ({bm['turning_frames']} of {bm['frames']} frames turning: yaw rate above "
                         f"{bm['turn_rate_deg_s']:g} deg/s within the last {bm['turn_window_s']:g} s; docs/evaluation.md):")
            for name in ("straight", "turning"):
                parts = []
                for group in ("all", "painted"):
                    cc = bm[name][group]
                    r2 = cc["p95_reduction_pct"]
                    parts.append(f"{group} n={cc['raw']['dC0']['n']} dC0 {r2['dC0']}% dC1 {r2['dC1']}%")
                lines.append(f"    {name:9s} p95 reduction: " + "; ".join(parts))
    for group, h in d.get("filter_headroom", {}).items():
        if h["n"] >= 2:
            red = h["p95_reduction_pct"]
            ws = {k: " / ".join("-" if v[k] is None else f"{v[k]:.1f}" for v in red.values()) for k in ("dC0", "dC1")}
            lines.append(f"  headroom, {group} lines: an ideal causal mean of the raw errors over the last {' / '.join(red)} "
                         f"frames would cut p95 dC0 by {ws['dC0']} %, dC1 by {ws['dC1']} % (lag-1 autocorrelation "
                         f"{h['lag1_autocorr']['dC0']} / {h['lag1_autocorr']['dC1']}, bias share {h['bias_share']['dC0']} / "
                         f"{h['bias_share']['dC1']}; docs/evaluation.md)")
    if "failures" in d:
        fl = format_tally(d["failures"])
        if fl:
            lines += ["", "Failures of the painted lines (" + ("filtered" if "lines_filtered" in d else "raw")
                      + "; mask coverage of the missed ones, nearest detection; docs/evaluation.md)", *fl]
    v = d["vehicles"]
    fmt = _f
    lines += ["", f"vehicles: AP@0.7 {fmt(v['ap_iou0.7'])}  AR@0.7 {fmt(v['ar_iou0.7'])}  ({v['gt_boxes']} gt boxes)",
              "segmentation IoU: " + "  ".join(f"{k} {fmt(x)}" for k, x in d["segmentation_iou"].items()),
              "stage ms (mean): " + "  ".join(f"{k} {x:.2f}" for k, x in d["stage_ms_mean"].items())]
    return "\n".join(lines)


def save_plot(ev: SequenceEval, path: str | Path) -> None:
    from linemark.eval.curves import plot_curves
    curves = {"without filtering": ev.raw.error_array()}
    if ev.filtered is not None:
        curves["with filtering"] = ev.filtered.error_array()
    plot_curves(path, curves, title=f"{', '.join(ev.names)} ({ev.perception})")

"""Sweep fitting and backend settings over sequences with ground truth: one pooled row per combination.

    python -m linemark.eval.sweep SEQ [SEQ ...] --vary backend.meas_ref_length_m=0,16,32 [--vary ...]
        [--set SECTION.FIELD=VALUE ...] [--perception net|gt|gt-noisy] [--perception-cache DIR] [--json FILE]

Every combination of the ``--vary`` values (their Cartesian product, the first ``--vary`` slowest) runs
``evaluate_sequence`` on every sequence with the ``--set`` fields and that combination (``SECTION.FIELD=VALUE``:
``linemark/commands/run.py``, ``parse_overrides``), and prints one row: the filtered FD / MD % per landmark type
over all the sequences pooled (counts added), the p95 reduction of dC0 / dC1 by filtering over the pooled common
pairs, all lines and painted ones (issue 5's MS3), and the missed lines raw -> filtered. With ``--perception net``
and ``--perception-cache DIR`` the network runs once per sequence (``linemark/net/frame_cache.py``); the first
combination fills the cache. ``--json`` writes every row's settings and numbers. This is how session 28 chose
``BackendConfig.meas_ref_length_m`` on the tuning layouts (``docs/evaluation.md``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

from tqdm import tqdm

from linemark.errors import LineMarkError
from linemark.eval.bootstrap import TYPES, paired_difference
from linemark.fileio import atomic_write_text


def parse_vary(items: list[str]) -> list[tuple[str, list[str]]]:
    """``SECTION.FIELD=V1,V2,...`` strings -> [(``SECTION.FIELD``, [V1, V2, ...])] (the values as text; they are
    typed by :func:`~linemark.commands.run.parse_overrides`). LineMarkError for an item without values."""
    out = []
    for item in items:
        key, sep, values = item.partition("=")
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not key.strip() or not vals:
            raise LineMarkError(f"--vary {item!r}: expected SECTION.FIELD=V1,V2,...")
        out.append((key.strip(), vals))
    return out


def combinations(vary: list[tuple[str, list[str]]]) -> list[list[str]]:
    """Every combination as ``SECTION.FIELD=VALUE`` strings, the first field slowest."""
    if not vary:
        return [[]]
    keys = [k for k, _ in vary]
    return [[f"{k}={v}" for k, v in zip(keys, combo, strict=True)] for combo in itertools.product(*(v for _, v in vary))]


def summary_row(report: dict) -> dict:
    """The pooled numbers of one ``report_json`` (of merged sequences) that a sweep compares."""
    lines, raw = report["lines"], report["lines_raw"]
    ec = report["errors_common"]
    return {
        "fd_md_pct": {t: [lines[t]["fd_pct"], lines[t]["md_pct"]] for t in TYPES},
        "false_missed": {t: [lines[t]["false_detections"], lines[t]["missed"]] for t in TYPES},
        "p95_reduction_pct": {"all": [ec["p95_reduction_pct"]["dC0"], ec["p95_reduction_pct"]["dC1"]],
                              "painted": [ec["painted"]["p95_reduction_pct"]["dC0"],
                                          ec["painted"]["p95_reduction_pct"]["dC1"]]},
        "missed_raw_filtered": [sum(raw[t]["missed"] for t in TYPES), sum(lines[t]["missed"] for t in TYPES)],
    }


def format_difference(diff: dict) -> str:
    """One line of a :func:`~linemark.eval.bootstrap.paired_difference`: per type with lines, FD and MD B - A
    in points and the interval."""
    parts = []
    for t, d in diff.items():
        if d["fd_pct"]["diff"] is None and d["md_pct"]["diff"] is None:
            continue
        cell = []
        for name in ("fd_pct", "md_pct"):
            r = d[name]
            iv = r["interval"]
            cell.append("-" if r["diff"] is None else f"{r['diff']:+.1f}" + ("" if iv is None else f" [{iv[0]:+.1f},{iv[1]:+.1f}]"))
        parts.append(f"{t[:4]} {' / '.join(cell)}")
    return "  ".join(parts)


def _pct(v) -> str:
    return "    -" if v is None else f"{v:5.1f}"


def format_row(settings: list[str], row: dict) -> str:
    fdmd = "  ".join(f"{t[:4]} {_pct(a)}/{_pct(b)}" for t, (a, b) in row["fd_md_pct"].items())
    (a0, a1), (p0, p1) = row["p95_reduction_pct"]["all"], row["p95_reduction_pct"]["painted"]
    mr, mf = row["missed_raw_filtered"]
    return (f"{' '.join(settings) or '(defaults)'}\n    FD/MD % {fdmd}  |  p95 reduction all {_pct(a0)}/{_pct(a1)} "
            f"painted {_pct(p0)}/{_pct(p1)}  |  missed {mr} -> {mf}")


def run_sweep(sequences: list[str], vary: list[tuple[str, list[str]]], fixed: list[str], perception: str = "net",
              perception_cache: str | None = None, progress: bool = True, refiner="auto",
              baseline: bool = False) -> list[dict]:
    """One row (:func:`summary_row` plus its ``settings`` and the primary lines' ``frame_counts``) per combination of
    ``vary``, with ``fixed`` applied first; ``baseline``: a first row with ``fixed`` alone."""
    from linemark.backend import BackendConfig
    from linemark.commands.run import with_overrides
    from linemark.data.sequence import Sequence
    from linemark.eval.report import evaluate_sequence, merge, report_json
    from linemark.fitting import FittingConfig
    from linemark.pipeline import PipelineConfig

    combos = ([[]] if baseline else []) + combinations(vary)
    configs = []
    for combo in combos:          # every setting is checked before anything runs
        sections = with_overrides({"fitting": FittingConfig(), "backend": BackendConfig()}, fixed)
        sections = with_overrides(sections, combo, "--vary")
        configs.append(PipelineConfig(fitting=sections["fitting"], backend=sections["backend"]))
    seqs = [Sequence.open(s) for s in sequences]
    runtime = None
    if perception == "net":
        from linemark.net.runtime import LineMarkRuntime
        from linemark.pipeline import resolve_refiner
        runtime = LineMarkRuntime.load(None)
        refiner = resolve_refiner(refiner, runtime)         # loaded once for every sequence and combination
    rows = []
    for combo, cfg in tqdm(list(zip(combos, configs, strict=True)), desc="sweep", disable=not progress):
        evs = [evaluate_sequence(s, cfg, perception, progress=False, runtime=runtime,
                                 perception_cache=perception_cache, refiner=refiner) for s in seqs]
        ev = merge(evs) if len(evs) > 1 else evs[0]
        if ev.cache_reads is not None and ev.cache_reads[1]:
            print(f"perception cache {perception_cache}: {ev.cache_reads[0]} frames read, {ev.cache_reads[1]} inferred",
                  file=sys.stderr)
        rep = report_json(ev)
        rows.append({"settings": fixed + combo, **summary_row(rep),
                     "frame_counts": rep["frame_counts"]["filtered" if "filtered" in rep["frame_counts"] else "raw"]})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m linemark.eval.sweep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+", help="sequence folders with ground truth")
    ap.add_argument("--vary", action="append", default=[], metavar="SECTION.FIELD=V1,V2,...",
                    help="a field and its values to sweep (repeatable: every combination)")
    ap.add_argument("--set", dest="fixed", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                    help="a field held at a value in every combination (repeatable)")
    ap.add_argument("--perception", default="net", choices=("net", "gt", "gt-noisy"))
    ap.add_argument("--perception-cache", default=None, metavar="DIR",
                    help="with --perception net: the network's outputs per frame, kept and read back (strongly advised)")
    ap.add_argument("--refiner", default="auto", metavar="auto|none|PATH",
                    help="with --perception net: the key-point refiner (as linemark eval --refiner; default auto)")
    ap.add_argument("--baseline", action="store_true",
                    help="run the --set settings alone first, and give every other row's FD / MD difference from it "
                         "with its 90 %% interval (a paired block bootstrap over the frames, linemark/eval/bootstrap.py)")
    ap.add_argument("--json", default=None, metavar="FILE", help="write every row here")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    try:
        rows = run_sweep(a.sequences, parse_vary(a.vary), a.fixed, a.perception, a.perception_cache,
                         progress=not a.no_progress, refiner=a.refiner, baseline=a.baseline)
    except LineMarkError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{len(a.sequences)} sequence(s), pooled; filtered lines")
    for k, r in enumerate(rows):
        print(format_row(r["settings"], r))
        if a.baseline and k:
            r["vs_baseline"] = paired_difference(rows[0]["frame_counts"], r["frame_counts"])
            print("    vs baseline: " + format_difference(r["vs_baseline"]))
    if a.json:
        atomic_write_text(Path(a.json), json.dumps({"sequences": a.sequences, "rows": rows}, indent=1))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

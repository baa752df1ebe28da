"""Shared helpers of the scale tests: serial references and result comparison."""

from __future__ import annotations

import json
from pathlib import Path


def without_timings(d: dict) -> dict:
    """A report / result dict without its measured times (they differ between any two runs)."""
    d = dict(d)
    for k in ("stage_ms_mean", "stage_ms"):
        d.pop(k, None)
    return d


def serial_eval_report(paths, config, perception="gt-noisy", seed=0) -> dict:
    from linemark.eval import evaluate_sequence, merge, report_json

    evals = [evaluate_sequence(p, config, perception, seed, progress=False) for p in paths]
    return without_timings(report_json(merge(evals) if len(evals) > 1 else evals[0]))


def run_outputs(out_dir: Path) -> tuple[dict, dict[str, dict]]:
    """(summary without timings, {frame file name: frame JSON without timings})."""
    out_dir = Path(out_dir)
    summary = without_timings(json.loads((out_dir / "summary.json").read_text()))
    frames = {p.name: without_timings(json.loads(p.read_text())) for p in sorted((out_dir / "frames").glob("*.json"))}
    return summary, frames

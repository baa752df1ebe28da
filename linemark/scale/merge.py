"""Merging shard results into exactly what a serial run writes.

* :class:`EvalAssembler` rebuilds one sequence's :class:`~linemark.eval.report.SequenceEval` from its
  perceive shards: the line scorers are fed frame by frame after the ordered filter (as in
  ``evaluate_sequence``), the box and segmentation scorers of the shards are concatenated in shard
  order (= frame order, so AP's score ties break the same way). Sequences are then combined with
  ``linemark.eval.merge`` as the serial command does.
* :class:`RunAssembler` writes one sequence's ``frames/<i>.json`` (through ``linemark.results.write_result``)
  and the ``summary.json`` of ``linemark run``, with the same fields and skipped-frame lines.

Only the measured stage timings differ from a serial run, as they differ between any two runs.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from linemark.fileio import atomic_write_text
from linemark.scale.jobs import FrameRecord, OrderedFilter, PerceiveOutput


class EvalAssembler:
    """One sequence of ``eval``: feed :meth:`add` every shard (any order), then :meth:`finish`."""

    def __init__(self, name: str, bev_spec, config, perception: str, rule, num_shards: int) -> None:
        from linemark.eval.metrics import BoxScorer, LineScorer, SegScorer
        from linemark.eval.report import SequenceEval

        self.rule = rule
        self.ev = SequenceEval([name], perception, config.filtering)
        self.ev.raw = LineScorer(bev_spec, rule)
        self.ev.filtered = LineScorer(bev_spec, rule) if config.filtering else None
        self._boxes: dict[int, BoxScorer] = {}
        self._seg = SegScorer()
        self.skipped: list[tuple[int, str]] = []
        self.filter = OrderedFilter(bev_spec, config, num_shards, self._on_frame)
        self._motion: list[tuple[int, float, float]] = []   # as evaluate_sequence: which frames are turning

    def add(self, shard_index: int, out: PerceiveOutput | None) -> None:
        if out is not None:
            self._boxes[shard_index] = out.boxes
            self._seg.confusion += out.seg.confusion
            self.skipped += out.skipped
        self.filter.add(shard_index, out)

    def _on_frame(self, res, rec: FrameRecord) -> None:
        from linemark.eval.motion import yaw_of
        from linemark.results import STAGES

        if rec.gt_segments is None:
            return
        ev = self.ev
        ev.score_lines(res.index, res.raw_lines, res.filtered_lines, rec.gt_segments, rec.gt_coverage, self.rule)
        for k in STAGES:
            ev.stage_ms[k].append(res.stage_ms.get(k, 0.0))
        ev.frames += 1
        self._motion.append((res.index, res.timestamp_s, yaw_of(res.T_world_ego)))

    def finish(self):
        """The sequence's ``SequenceEval`` (call once every shard was added)."""
        if not self.filter.done:
            raise RuntimeError("EvalAssembler.finish before every shard was added")
        for k in sorted(self._boxes):
            b = self._boxes[k]
            self.ev.boxes.merge(b)
        self.ev.seg = self._seg
        self.ev.set_motion(self._motion)
        return self.ev


class RunAssembler:
    """One sequence of ``run``: writes each frame's result as it leaves the ordered filter."""

    def __init__(self, name: str, bev_spec, config, perception: str, out_dir: Path, num_shards: int) -> None:
        from linemark.results import STAGES

        self.name, self.config, self.perception, self.out_dir = name, config, perception, Path(out_dir)
        self.stage: dict[str, list[float]] = {k: [] for k in STAGES}
        self.done = 0
        self.skipped: list[tuple[int, str]] = []
        self.filter = OrderedFilter(bev_spec, config, num_shards, self._on_frame)

    def add(self, shard_index: int, out: PerceiveOutput | None) -> None:
        if out is not None:
            self.skipped += out.skipped
        self.filter.add(shard_index, out)

    def _on_frame(self, res, rec: FrameRecord) -> None:
        from linemark.results import STAGES, write_result

        write_result(self.out_dir, res)
        for k in STAGES:
            self.stage[k].append(res.stage_ms.get(k, 0.0))
        self.done += 1

    def summary(self, failed: list[str] | None = None) -> dict:
        """The ``summary.json`` dict of ``linemark run`` (plus ``failed_shards`` only if some failed)."""
        d = {
            "format": "linemark.run_summary", "version": 1, "sequence": self.name, "frames": self.done,
            "skipped": [f"frame {i}: {msg}" for i, msg in sorted(self.skipped)],
            "perception": self.perception, "filtering": self.config.filtering,
            # (the config as the pipelines resolved it with the perception's calibrations, as a serial run writes it)
            "config": dataclasses.asdict(self.filter.resolved if self.filter.resolved is not None else self.config),
            "stage_ms_mean": {k: float(np.mean(v)) if v else 0.0 for k, v in self.stage.items()},
        }
        if failed:
            d["failed_shards"] = list(failed)
        return d

    def write_summary(self, failed: list[str] | None = None) -> dict:
        d = self.summary(failed)
        atomic_write_text(self.out_dir / "summary.json", json.dumps(d, indent=1))
        return d


def skipped_ranges(skipped: list[tuple[int, str]]) -> str:
    """[(3, ..), (4, ..), (9, ..)] -> '3-4, 9' (frame runs, for one-line reports)."""
    from linemark.data.sequence import _ranges

    return _ranges(sorted(i for i, _ in skipped))

"""The shard functions of ``linemark run`` / ``eval`` and the ordered filtering that follows them.

The pipeline splits into a stateless part and a stateful part:

1. **perceive** (in the workers, sharded by frame range): decode, stitch, perception (network or
   ground-truth oracle), line fitting, and for ``eval`` the scores that do not depend on filtering
   (vehicle boxes, segmentation confusion, the frame's ground-truth segments). Every frame's output
   depends on that frame alone, so shards can be cut anywhere and run anywhere.
2. **filter** (in the driver, streaming): the Kalman backend runs over the fitted lines of each
   sequence in frame order, as shard results arrive in order, followed by the line scoring (eval)
   or the frame-result files (run). The filter sees exactly the frames, in exactly the order, that
   one serial ``Pipeline`` would, so its output does not depend on the sharding at all: the warm-up
   at every shard boundary is the whole history before it. (A cold start with a fixed warm-up would
   only approximate this: track ids, births and sub-pixel states would change with the shard size.)

Records carry only what the filter needs (lines, boxes, pose, timings), a few kB per frame; masks and
images stay in the workers.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from linemark.errors import LineMarkError
from linemark.scale.executor import report_frames
from linemark.structures import LineDetections, VehicleBoxes


@dataclass(frozen=True)
class JobSpec:
    """What every perceive shard of one command needs (picklable, hashable).

    ``config`` is the command's ``PipelineConfig``; ``decode_images`` False skips image decoding when
    neither perception nor stitching needs pixels (as ``linemark.pipeline.run_sequence`` does);
    ``score`` True also prepares the evaluation (ground-truth segments, box and segmentation scores).
    """

    config: object
    perception: str = "gt"
    seed: int = 0
    decode_images: bool = True
    score: bool = False
    rule: object = None


@dataclass
class FrameRecord:
    """One perceived frame: fitted lines in ego metres, boxes in fisheye px, pose, stage ms."""

    index: int
    timestamp_s: float
    T_world_ego: np.ndarray | None
    vehicles: VehicleBoxes
    raw_lines: LineDetections
    stage_ms: dict[str, float]
    gt_segments: list | None = None   # eval only: linemark.eval.matching.GtSegment of this frame
    gt_coverage: np.ndarray | None = None  # eval only: their mask coverage (linemark.eval.diagnosis)
    cars_m: np.ndarray | None = None  # the parked cars (K, 2) ego m of the boundary line (for the filter)
    cars_var_m2: np.ndarray | None = None  # ... and their variances (K,) m^2
    keypoints_m: np.ndarray | None = None  # ... and their key points before the contact refinement (K, 2) ego m


@dataclass
class PerceiveOutput:
    """Result of one perceive shard: its records in frame order, frames it could not read, and (eval)
    the box and segmentation scorers over its frames."""

    start: int
    stop: int
    records: list[FrameRecord] = field(default_factory=list)
    skipped: list[tuple[int, str]] = field(default_factory=list)
    boxes: object = None
    seg: object = None
    boundary_rule: object = None      # linemark.pipeline.BoundaryRule of the sequence (for the filter)
    config: object = None             # the worker pipeline's PipelineConfig, resolved with its perception's
                                      # calibrations (linemark.pipeline.resolve_config; filtering off there)


_CACHE: dict[tuple, tuple] = {}


def _open(seq_path: str, job: JobSpec):
    """(sequence, pipeline) for this process, built once per sequence and job (the stitch LUT is costly)."""
    key = (seq_path, job)
    if key not in _CACHE:
        from linemark.data.sequence import Sequence
        from linemark.pipeline import Pipeline, make_perception

        seq = Sequence.open(seq_path)
        cfg = dataclasses.replace(job.config, filtering=False)  # the filter runs later, in order
        pipe = Pipeline(seq.rig, seq.bev_spec, cfg, make_perception(job.perception, job.seed, cfg.score_threshold))
        _CACHE.clear()  # one sequence at a time per worker keeps memory flat
        _CACHE[key] = (seq, pipe)
    return _CACHE[key]


def shard_key(seq_path: str, start: int, stop: int, *rest) -> str:
    """The shard's report name, ``<sequence folder>[start:stop]`` (for :class:`~linemark.scale.chaos.FailFirst`)."""
    return f"{Path(seq_path).name}[{start}:{stop}]"


def perceive_frames(seq_path: str, start: int, stop: int, job: JobSpec, finish: bool = False):
    """Shard function: frames ``start .. stop-1`` through everything but the filter (see module doc).

    Returns a :class:`PerceiveOutput`. With ``finish`` (eval only, the shard is the whole sequence)
    the filter and the scoring run here too and a :class:`FinishedEval` comes back instead, so
    many short sequences cost the driver nothing.
    """
    out = _perceive(seq_path, start, stop, job)
    if not finish:
        return out
    from linemark.scale.merge import EvalAssembler

    seq, _ = _open(seq_path, job)
    asm = EvalAssembler(seq.name, seq.bev_spec, job.config, job.perception, job.rule, 1)
    asm.add(0, out)
    return FinishedEval(asm.finish(), out.skipped)


@dataclass
class FinishedEval:
    """A whole sequence evaluated inside one shard: its ``SequenceEval`` and unreadable frames."""

    ev: object
    skipped: list[tuple[int, str]]


def _perceive(seq_path: str, start: int, stop: int, job: JobSpec) -> PerceiveOutput:
    from linemark.data.sequence import Frame

    seq, pipe = _open(seq_path, job)
    out = PerceiveOutput(start, stop, boundary_rule=pipe.boundary_rule, config=pipe.config)
    visibility = None
    if job.score:
        from linemark.data.visibility import PaintVisibility
        from linemark.eval.diagnosis import segment_coverage
        from linemark.eval.matching import frame_segments
        from linemark.eval.metrics import BoxScorer, SegScorer, camera_heights
        out.boxes, out.seg = BoxScorer(), SegScorer()
        visibility = None if job.rule.count_hidden_paint else PaintVisibility(seq.rig, seq.bev_spec, pipe.stitcher)
    for i in range(start, stop):
        t = time.perf_counter()
        try:
            frame = seq[i] if job.decode_images else Frame(i, float(seq.timestamps_s[i]), {}, seq.pose(i),
                                                           seq.ground_truth(i))
        except LineMarkError as exc:
            out.skipped.append((i, str(exc)))
            report_frames(1)
            continue
        res = pipe.process(frame, decode_ms=(time.perf_counter() - t) * 1e3)
        rec = FrameRecord(res.index, res.timestamp_s, res.T_world_ego, res.vehicles, res.raw_lines, dict(res.stage_ms),
                          cars_m=res.cars_m, cars_var_m2=res.cars_var_m2, keypoints_m=res.keypoints_m)
        if job.score and frame.gt is not None:
            gt = frame.gt
            rec.gt_segments = frame_segments(gt, seq.bev_spec, job.rule, visibility)
            rec.gt_coverage = segment_coverage(res.masks.labels, rec.gt_segments, seq.bev_spec, job.rule)
            out.boxes.add_boxes(res.vehicles, gt.vehicles_2d, gt.occlusion, camera_heights(seq.rig, gt.vehicles_2d.camera))
            out.seg.add(res.masks.labels, gt.bev_mask)
        out.records.append(rec)
        report_frames(1)
    return out


class OrderedFilter:
    """Driver side of one sequence: takes shard outputs in any order, runs the backend over them in
    frame order, and calls ``on_frame(FrameResult, record)`` for every frame.

    A shard that failed for good is passed as ``None``: its frames are missing, exactly as unreadable
    frames are in a serial run (the backend sees a time gap).
    """

    def __init__(self, bev_spec, config, num_shards: int, on_frame: Callable) -> None:
        self.config = config
        self.bev_spec = bev_spec
        # from the first shard output in frame order: the config as the workers' pipelines resolved it with their
        # perception's calibrations (the filter's backend config among them), and the tracker made with it
        self.resolved = None
        self.tracker = None
        self._pending: dict[int, PerceiveOutput | None] = {}
        self._next = 0
        self.num_shards = num_shards
        self.on_frame = on_frame
        self.boundary_rule = None     # from the first shard output (the sequence's rig and fitting config)

    @property
    def done(self) -> bool:
        return self._next >= self.num_shards

    def add(self, shard_index: int, output: PerceiveOutput | None) -> None:
        self._pending[shard_index] = output
        while self._next in self._pending:
            out = self._pending.pop(self._next)
            self._next += 1
            if out is not None and self.tracker is None:
                from linemark.backend import LineTracker

                self.boundary_rule = out.boundary_rule
                self.resolved = (self.config if out.config is None
                                 else dataclasses.replace(out.config, filtering=self.config.filtering))
                self.tracker = LineTracker(self.bev_spec, self.resolved.backend)
            if out is not None:
                for rec in out.records:
                    self._filter(rec)

    def _filter(self, rec: FrameRecord) -> None:
        from linemark.results import FrameResult

        t = time.perf_counter()
        raw, filtered, events = rec.raw_lines, rec.raw_lines, ()
        if self.config.filtering:
            o = self.tracker.step(rec.raw_lines, rec.T_world_ego, rec.timestamp_s, cars_m=rec.cars_m,
                                  boundary_rule=self.boundary_rule, cars_var_m2=rec.cars_var_m2)
            raw, filtered, events = o.raw, o.filtered, o.events
        ms = dict(rec.stage_ms)
        ms["backend"] = (time.perf_counter() - t) * 1e3
        # masks / bev / gt stay in the worker; the JSON writer and scorers do not need them.
        res = FrameResult(rec.index, rec.timestamp_s, None, None, rec.vehicles, raw, filtered, ms,  # type: ignore[arg-type]
                          rec.T_world_ego, tuple(events), self.config.filtering, cars_m=rec.cars_m,
                          cars_var_m2=rec.cars_var_m2, keypoints_m=rec.keypoints_m)
        self.on_frame(res, rec)

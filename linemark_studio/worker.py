"""The pipeline worker: runs the full pipeline behind the UI, in its own thread, never in callbacks.

There are named *runs* (``"A"`` = filtering on, ``"B"`` = filtering off by default, for Compare),
each with its own :class:`StudioParams` and its own stateful pipeline (the Kalman backend carries
state from frame to frame, so a run is computed in frame order). Results are cached per run and
frame. Changing a run's parameters bumps its generation and re-runs it from the first affected
frame; until the worker gets there the views show the newest frame available and say so.

The worker processes, in priority order: frames some client is waiting for, then the rest of the
sequence (prefetch), so stepping through cached frames costs only drawing.

Frames overlap: while the worker thread runs frame k through the stateful part of the pipeline
(fitting, the backend), two *prepare* threads decode and stitch frames k + 1 and k + 2 and run their
perception stage (the network; onnxruntime, cv2 and most of numpy release the GIL), so a 2-core
machine keeps both cores busy. Every frame still goes through the whole pipeline, in order; a
prepared output is used only for the frame and perception it was made for (else the perception runs
inline). Frames are prepared only for the run and frames the worker computes next (with ``prefetch``
off: only up to what a client waits for).

Runs with the same perception (A and B by default) share it: a prepared output one run has used is
kept (the last :data:`USED_KEPT` frames) until the other runs have computed that frame, so each frame's
network runs once however many runs need it, and the runner's pipeline fits each frame once for runs
whose fitting parameters are equal (``runner._shared_fit_pipeline``); only the backends differ.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

from linemark.errors import LineMarkError
from linemark.structures import LineDetections, VehicleBoxes
from linemark_studio.runner import PipelineRunner, StudioParams, StudioResult
from linemark_studio.source import SequenceSource

log = logging.getLogger("linemark_studio.worker")

USED_KEPT = 4  # prepared frames kept for the other runs of the same perception (see PipelineWorker._used)

ResultListener = Callable[[str, int], None]


@dataclass
class _Run:
    params: StudioParams
    runner: PipelineRunner | None = None
    generation: int = 0
    results: dict[int, StudioResult] = field(default_factory=dict)
    next_frame: int = 0  # results[0..next_frame-1] are valid for this generation


class PipelineWorker:
    """Owns the runs and the thread. ``result(run, i)`` is non-blocking; ``wait_for`` blocks."""

    def __init__(self, source: SequenceSource, runs: dict[str, StudioParams],
                 make_runner: Callable[[SequenceSource, StudioParams], PipelineRunner]):
        self.source = source
        self._make_runner = make_runner
        self._runs: dict[str, _Run] = {k: _Run(p) for k, p in runs.items()}
        self._cv = threading.Condition()
        self._wanted: dict[str, tuple[int, str | None]] = {}  # client id -> (frame it waits for, run or None = all)
        self._listeners: list[ResultListener] = []
        self._stop = False
        self._paused = False
        self.prefetch = True
        # frames prepared ahead (decode, stitch, perception), each in its own prepare thread: two, so
        # that the perception of two frames overlaps and no single thread bounds the frame rate; 0: off
        self.ahead = 2
        self.busy_s = 0.0
        self.busy_cpu_s = 0.0  # CPU time of the worker thread (independent of other load on the machine)
        self.prepare_cpu_s = 0.0  # CPU time of the prepare threads (decode, stitch, perception ahead)
        self.frames_done = 0
        self._prepared: OrderedDict[tuple, Future] = OrderedDict()  # (perception key, frame) -> (fd, Prepared)
        # prepared outputs already used by one run, kept for the other runs with the same perception
        # (A and B by default): each frame's perception (the network) runs once, not once per run
        self._used: OrderedDict[tuple, tuple] = OrderedDict()  # (perception key, frame) -> (fd, Prepared)
        self._pool: ThreadPoolExecutor | None = None
        self._thread = threading.Thread(target=self._loop, name="linemark-studio-worker", daemon=True)

    # ------------------------------------------------------------- lifecycle
    def start(self) -> PipelineWorker:
        self._thread.start()
        return self

    def stop(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout=10)
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def add_listener(self, fn: ResultListener) -> None:
        self._listeners.append(fn)

    # ------------------------------------------------------------- queries
    @property
    def run_names(self) -> list[str]:
        return list(self._runs)

    def params(self, run: str) -> StudioParams:
        return self._runs[run].params

    def result(self, run: str, frame: int) -> StudioResult | None:
        with self._cv:
            r = self._runs[run]
            return r.results.get(int(frame)) if int(frame) < r.next_frame else None

    def latest_at_or_before(self, run: str, frame: int) -> StudioResult | None:
        with self._cv:
            r = self._runs[run]
            k = min(int(frame), r.next_frame - 1)
            return r.results.get(k) if k >= 0 else None

    def progress(self, run: str) -> int:
        """How many frames of ``run`` are computed for its current parameters."""
        with self._cv:
            return self._runs[run].next_frame

    def results(self, run: str) -> list[StudioResult]:
        with self._cv:
            r = self._runs[run]
            return [r.results[i] for i in range(r.next_frame)]

    def want(self, client: str, frame: int, run: str | None = None) -> None:
        """A client now shows ``frame`` of ``run`` (None: of every run): compute up to it first."""
        with self._cv:
            self._wanted[client] = (int(frame), run)
            self._cv.notify_all()

    def forget(self, client: str) -> None:
        with self._cv:
            self._wanted.pop(client, None)

    def wait_for(self, run: str, frame: int, timeout: float = 30.0) -> StudioResult | None:
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                r = self._runs[run]
                if int(frame) < r.next_frame:
                    return r.results[int(frame)]
                left = deadline - time.monotonic()
                if left <= 0 or self._stop:
                    return None
                self._cv.wait(min(left, 0.5))

    # ------------------------------------------------------------- control
    def set_params(self, run: str, params: StudioParams) -> None:
        """New parameters for ``run``: re-run it from the first frame they affect."""
        with self._cv:
            r = self._runs[run]
            if params == r.params:
                return
            first = r.params.first_affected_frame(params)
            r.params = params
            r.generation += 1
            r.runner = None  # stateful pipeline: rebuilt and re-run from `first` (0 for stateful params)
            r.results = {k: v for k, v in r.results.items() if k < first}
            r.next_frame = min(r.next_frame, first)
            self._cv.notify_all()

    def pause(self, paused: bool) -> None:
        with self._cv:
            self._paused = paused
            self._cv.notify_all()

    # ------------------------------------------------------------- the thread
    def _wanted_by(self, name: str) -> int:
        return max((f for f, run in self._wanted.values() if run in (None, name)), default=-1)

    def _pick(self) -> tuple[str, int, int] | None:
        """(run, frame, generation) to compute next, or None when idle."""
        n = len(self.source)
        behind = [(name, r) for name, r in self._runs.items() if r.next_frame < n]
        if not behind:
            return None
        wanted = self._wanted_by
        urgent = [(name, r) for name, r in behind if r.next_frame <= wanted(name)]
        if urgent:
            name, r = min(urgent, key=lambda nr: nr[1].next_frame)
            return name, r.next_frame, r.generation
        if not self.prefetch:
            return None
        # prefetch: the runs clients look at first (so playback is never slowed by the other run)
        name, r = min(behind, key=lambda nr: (wanted(nr[0]) < 0, nr[1].next_frame))
        return name, r.next_frame, r.generation

    # ------------------------------------------------------------- preparing ahead
    def _prepare_job(self, runner, frame: int):
        """Prepare thread: decode + stitch frame ``frame`` (source cache) and run its perception."""
        c0 = time.thread_time()
        try:
            fd = self.source.frame(frame)
            return fd, (None if fd.error else runner.prepare(fd))
        finally:
            with self._cv:
                self.prepare_cpu_s += time.thread_time() - c0

    def _prepare_ahead(self, name: str, runner, frame: int) -> None:
        """Start preparing ``frame`` of run ``name`` if the worker will compute it next (called with
        the lock held). Never more than :attr:`ahead` jobs in flight or kept."""
        if self.ahead <= 0 or not getattr(runner, "can_prepare", False) or frame >= len(self.source):
            return
        if not (self.prefetch or frame <= self._wanted_by(name)):
            return  # nobody will ask for it: do not spend CPU on it
        key = (runner.perception_key, frame)
        if key in self._prepared:
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max(1, self.ahead), thread_name_prefix="linemark-studio-prepare")
        self._prepared[key] = self._pool.submit(self._prepare_job, runner, frame)
        while len(self._prepared) > self.ahead + 1:  # + 1: the one being taken now
            _, old = self._prepared.popitem(last=False)
            old.cancel()

    def _take_prepared(self, runner, frame: int) -> Future | tuple | None:
        """The prepare job of ``frame`` for ``runner``'s perception, or the (fd, Prepared) another run
        used already, or None (called with the lock held)."""
        key = (getattr(runner, "perception_key", None), frame)
        fut = self._prepared.pop(key, None)
        return fut if fut is not None else self._used.get(key)

    def _keep_for_siblings(self, name: str, runner, frame: int, fd, prepared) -> None:
        """Keep ``prepared`` while another run with the same perception has yet to compute ``frame``
        (called with the lock held); at most ``USED_KEPT`` frames are kept."""
        key = (getattr(runner, "perception_key", None), frame)
        if prepared is None or key in self._used:
            return
        # (a run without a runner yet may turn out to share the perception: kept for it too)
        if not any(other != name and r.next_frame <= frame and (r.runner is None or r.runner.perception_key == key[0])
                   for other, r in self._runs.items()):
            return
        self._used[key] = (fd, prepared)
        while len(self._used) > USED_KEPT:
            self._used.popitem(last=False)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (self._paused or self._pick() is None):
                    self._cv.wait(0.5)
                if self._stop:
                    return
                name, frame, gen = self._pick()  # type: ignore[misc]
                r = self._runs[name]
                if r.runner is None or frame == 0:
                    r.runner = self._make_runner(self.source, r.params)
                runner = r.runner
                fut = self._take_prepared(runner, frame)
                for k in range(1, self.ahead + 1):  # the next frames of this run, while this one is fitted
                    self._prepare_ahead(name, runner, frame + k)
            t0 = time.perf_counter()
            c0 = time.thread_time()
            try:
                fd = prepared = None
                if isinstance(fut, tuple):
                    fd, prepared = fut
                elif fut is not None and not fut.cancelled():
                    fd, prepared = fut.result()
                else:
                    fd = self.source.frame(frame)
                    if not fd.error and getattr(runner, "can_prepare", False):
                        prepared = runner.prepare(fd)
                res = runner.process(fd, prepared) if prepared is not None else runner.process(fd)
            except LineMarkError as exc:
                log.error("run %s frame %d: %s", name, frame, exc)
                res = StudioResult.failed(frame, str(exc))
            except Exception as exc:  # a pipeline bug must not kill the UI; say it, keep going
                log.exception("run %s frame %d failed", name, frame)
                res = StudioResult.failed(frame, f"pipeline error: {type(exc).__name__}: {exc}")
            dt = time.perf_counter() - t0
            dc = time.thread_time() - c0
            with self._cv:
                r = self._runs[name]
                if r.generation != gen or r.next_frame != frame:
                    continue  # parameters changed meanwhile: drop the stale result
                r.results[frame] = res
                r.next_frame = frame + 1
                self._keep_for_siblings(name, runner, frame, fd, prepared)
                self.busy_s += dt
                self.busy_cpu_s += dc
                self.frames_done += 1
                self._cv.notify_all()
            for fn in list(self._listeners):
                try:
                    fn(name, frame)
                except Exception:
                    log.exception("worker listener failed")


def empty_result(frame: int) -> StudioResult:
    return StudioResult(index=frame, bev=None, mask_labels=None, vehicles=VehicleBoxes.empty(),
                        raw_lines=LineDetections.empty(), filtered_lines=LineDetections.empty(),
                        stage_ms={}, error=None)


__all__ = ["PipelineWorker", "StudioParams", "StudioResult", "empty_result"]

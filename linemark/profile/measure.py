"""Measured per-stage timing (median / p95 / max over a run) and peak memory, on this machine.

:class:`StageTimer` is what a pipeline uses to time its stages::

    timer = StageTimer()
    with timer.stage("stitch"):
        bev = stitcher(images)
    ...
    stage_ms = timer.end_frame()          # {"stitch": 3.2, ...} for this frame, also kept in the history

:func:`measure_run` drives any ``process(frame) -> result`` whose result carries ``stage_ms``
(the pipeline's ``FrameResult``) over frames and returns a :class:`MeasuredProfile`.
"""

from __future__ import annotations

import os
import platform
import resource
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# The pipeline's stages in execution order (issue 6): input decode, stitching, network pre-process,
# inference, post-process, fitting, backend, publish.
STAGES: tuple[str, ...] = ("decode", "stitch", "preprocess", "inference", "postprocess", "fitting",
                           "backend", "publish")


class StageTimer:
    """Per-frame stage durations in milliseconds (``time.perf_counter``; re-entering a stage adds up)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self._clock = clock
        self._current: dict[str, float] = {}
        self.frames: list[dict[str, float]] = []

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = self._clock()
        try:
            yield
        finally:
            self.add(name, (self._clock() - t0) * 1e3)

    def add(self, name: str, ms: float) -> None:
        """Add ``ms`` to stage ``name`` of the current frame (for times measured elsewhere)."""
        self._current[name] = self._current.get(name, 0.0) + float(ms)

    @property
    def current(self) -> dict[str, float]:
        return dict(self._current)

    def end_frame(self) -> dict[str, float]:
        """Close the current frame: return its stage times and keep them in :attr:`frames`."""
        done, self._current = self._current, {}
        self.frames.append(done)
        return dict(done)

    def summary(self) -> dict[str, StageStats]:
        return summarize(self.frames)


@dataclass(frozen=True)
class StageStats:
    """Statistics of one stage over ``n`` frames (milliseconds)."""

    n: int
    median_ms: float
    p95_ms: float
    max_ms: float
    mean_ms: float

    @classmethod
    def from_samples(cls, samples_ms: Iterable[float]) -> StageStats:
        a = np.asarray(list(samples_ms), dtype=np.float64)
        if a.size == 0:
            return cls(0, float("nan"), float("nan"), float("nan"), float("nan"))
        return cls(int(a.size), float(np.median(a)), float(np.percentile(a, 95)), float(a.max()), float(a.mean()))

    def to_dict(self) -> dict[str, float]:
        return {"median_ms": self.median_ms, "p95_ms": self.p95_ms, "max_ms": self.max_ms,
                "mean_ms": self.mean_ms, "n": self.n}


def summarize(frames: Iterable[Mapping[str, float]]) -> dict[str, StageStats]:
    """Per-stage stats over frames plus ``"total"`` (the per-frame sum); known stages first, in order.

    A stage missing from a frame counts as 0 ms for that frame only if it appears in some other frame
    (a stage that was skipped, e.g. no vehicles to fit)."""
    frames = [dict(f) for f in frames]
    names = [s for s in STAGES if any(s in f for f in frames)]
    names += sorted({k for f in frames for k in f} - set(names))
    out = {s: StageStats.from_samples(f.get(s, 0.0) for f in frames) for s in names}
    out["total"] = StageStats.from_samples(sum(f.values()) for f in frames)
    return out


def peak_rss_mb() -> float:
    """Peak resident set size of this process (MiB) since start or the last :func:`reset_peak_rss`."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux, never reset


def reset_peak_rss() -> bool:
    """Restart the peak-RSS high-water mark at the current RSS (Linux >= 4.0); False where unsupported.
    Lets a run report its own peak, not that of earlier work in the process (e.g. generating the demo)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def current_rss_mb() -> float:
    """Current resident set size (MiB), from /proc where available."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return float("nan")


def host_info() -> dict[str, Any]:
    """What 'this machine' is, for the report."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = round(os.getloadavg()[0], 2)  # other processes competing for the cores skew the timings
    except OSError:
        load = None
    return {"cpu": cpu, "cores": os.cpu_count(), "loadavg_1m": load, "python": platform.python_version(),
            "system": platform.system()}


@dataclass(frozen=True)
class MeasuredProfile:
    """A measured run: per-stage stats (incl. ``"total"``), peak RSS, and what was run where."""

    stages: dict[str, StageStats]
    frames: int
    warmup: int
    peak_rss_mb: float
    wall_s: float
    model: str
    host: dict[str, Any] = field(default_factory=host_info)
    # CPU time the calling thread got / wall time over the counted frames: ~1 on an idle machine, well
    # below 1 when other processes compete for the cores (then every wall-clock time above is inflated)
    main_thread_cpu_share: float = float("nan")

    def median_ms(self, stage: str) -> float | None:
        s = self.stages.get(stage)
        return None if s is None or s.n == 0 else s.median_ms


def measure_run(process: Callable[[Any], Any], frames: Iterable[Any], *, warmup: int = 1, model: str = "",
                progress: bool = True, total: int | None = None) -> MeasuredProfile:
    """Run ``process`` on every frame; the first ``warmup`` results are not counted (caches, JIT, LUTs).

    ``process(frame)`` must return an object with ``stage_ms: Mapping[str, float]`` (the pipeline's
    ``FrameResult``) or that mapping itself.
    """
    from tqdm import tqdm

    samples: list[dict[str, float]] = []
    reset_peak_rss()
    t0 = time.perf_counter()
    counted_wall = counted_cpu = 0.0
    it = iter(tqdm(frames, total=total, desc="profile", unit="frame", disable=not progress))
    i = 0
    while True:
        w, c = time.perf_counter(), time.thread_time()
        try:
            frame = next(it)  # a generator may do the work here (``run_sequence``)
        except StopIteration:
            break
        res = process(frame)
        stage_ms = res if isinstance(res, Mapping) else res.stage_ms
        if i >= warmup:
            samples.append({k: float(v) for k, v in stage_ms.items()})
            counted_wall += time.perf_counter() - w
            counted_cpu += time.thread_time() - c
        i += 1
    wall = time.perf_counter() - t0
    share = counted_cpu / counted_wall if counted_wall > 0 else float("nan")
    return MeasuredProfile(stages=summarize(samples), frames=len(samples), warmup=warmup,
                           peak_rss_mb=peak_rss_mb(), wall_s=wall, model=model,
                           main_thread_cpu_share=min(share, 1.0))

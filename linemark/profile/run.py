"""The measured profile: run the real pipeline over N frames of a sequence and collect its stage timers.

The pipeline (:class:`linemark.pipeline.Pipeline`) times its own stages into ``FrameResult.stage_ms``;
this module only drives it (cycling over the sequence, with a backend reset at each wrap, when N is
larger than the sequence) and summarises with :func:`linemark.profile.measure.measure_run`.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

from linemark.errors import ConfigError, SequenceError
from linemark.profile.measure import MeasuredProfile, measure_run


def default_sequence(progress: bool = True) -> Path:
    """The demo sequence folder (generated once into the cache by :func:`linemark.data.demo.demo_sequence`)."""
    from linemark.data.demo import demo_sequence

    path, _ = demo_sequence(progress=progress)
    return Path(path)


def _cycle(pipe, seq, n_frames: int) -> Iterator:
    from linemark.pipeline import run_sequence

    n = len(seq)
    if n == 0:
        raise SequenceError(f"{seq.root}: the sequence has no frames to profile")
    done = 0
    for _ in itertools.count():
        pipe.reset()  # the backend must not see time running backwards at a wrap
        take = list(range(min(n, n_frames - done)))
        for res in run_sequence(pipe, seq, take, progress=False):
            done += 1
            yield res
        if done >= n_frames or not take:
            return


def _short(path: Path) -> str:
    """A repo-relative name for files inside the checkout (reports carry no machine paths)."""
    from linemark.paths import REPO_ROOT

    try:
        return str(path.resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def measure_pipeline(model: str | None = "small", frames: int = 30, sequence: str | Path | None = None,
                     perception: str = "net", warmup: int = 1, progress: bool = True) -> MeasuredProfile:
    """Time ``frames`` frames (after ``warmup`` more) of the pipeline with ``model`` on ``sequence``.

    ``perception``: ``net`` (the ONNX model through onnxruntime), ``gt`` or ``gt-noisy`` (no network:
    inference then measures the oracle). Returns per-stage median/p95/max and the process's peak RSS.
    """
    from linemark.data.sequence import Sequence
    from linemark.pipeline import GtPerception, NetPerception, NoisyGtPerception, Pipeline, PipelineConfig

    if frames < 1:
        raise ConfigError(f"frames: must be >= 1, got {frames}")
    seq_path = Path(sequence) if sequence is not None else default_sequence(progress)
    seq = Sequence.open(seq_path)
    config = PipelineConfig()
    if perception == "net":
        from linemark.net.runtime import LineMarkRuntime

        runtime = LineMarkRuntime.load(model)
        runtime.check_compatible(tuple(next(iter(seq.rig)).image_size), seq.bev_spec.shape, str(seq_path))
        perc = NetPerception(runtime, score_threshold=config.score_threshold)
        label = _short(Path(runtime.path))
    elif perception in ("gt", "gt-noisy"):
        if not seq.has_ground_truth:
            raise ConfigError(f"{seq_path}: perception '{perception}' needs ground truth (sequence.json field "
                              "'has_ground_truth')")
        perc = GtPerception() if perception == "gt" else NoisyGtPerception(0)
        label = f"perception '{perception}' (no network)"
    else:
        raise ConfigError(f"perception: {perception!r}, expected net, gt or gt-noisy")
    pipe = Pipeline(seq.rig, seq.bev_spec, config, perc)
    results = _cycle(pipe, seq, frames + warmup)
    return measure_run(lambda r: r, results, warmup=warmup, model=f"{label} on {seq_path.name}",
                       progress=progress, total=frames + warmup)

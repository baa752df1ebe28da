"""Sharded drivers of ``linemark eval`` and ``linemark run``: plan, map on an executor, merge in order.

    with make_executor("ray") as ex:
        res = eval_sequences(paths, config, "gt", executor=ex)
    report_json(merge(res.evals))     # the same numbers as the serial command

Failures: a shard that fails for good is listed in ``failed`` (one line each, with its name and
error); its frames are missing from the results, all other shards' results are still merged and
written. Unreadable frames inside a shard are listed per shard in ``notes`` (``lot_3[500:1000]: 6
unreadable frame(s): 620-625``) and skipped exactly as the serial commands skip them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from linemark.scale.executor import Executor, ShardTask
from linemark.scale.jobs import JobSpec, perceive_frames, shard_key
from linemark.scale.merge import EvalAssembler, RunAssembler, skipped_ranges
from linemark.scale.shards import DEFAULT_SHARD_FRAMES, split_frames

if TYPE_CHECKING:
    from linemark.geometry.bev import BevSpec


@dataclass
class BatchResult:
    """``evals``: one SequenceEval per scored sequence (eval); ``summary``: the run summary (run);
    ``unscored``: sequences without ground truth; ``failed``: one line per failed shard;
    ``notes``: one line per shard with unreadable frames."""

    evals: list = field(default_factory=list)
    summary: dict | None = None
    unscored: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    shards: int = 0
    wall_s: float = 0.0

    @property
    def frames(self) -> int:
        return sum(e.frames for e in self.evals) if self.summary is None else int(self.summary["frames"])


def _tasks(seq_path: str, n: int, job: JobSpec, shard_frames: int, finish_whole: bool = False) -> list[ShardTask]:
    parts = split_frames(n, shard_frames, 0)
    finish = finish_whole and len(parts) == 1
    return [ShardTask(shard_key(seq_path, a, b), (seq_path, a, b, job, finish), frames=b - a) for _, a, b in parts]


class _Finished:
    """Stands in for an assembler when the worker already filtered and scored the whole sequence."""

    def __init__(self) -> None:
        self.ev = None
        self.skipped: list = []

    def add(self, k, value) -> None:
        if value is not None:
            self.ev, self.skipped = value.ev, value.skipped

    def finish(self):
        return self.ev


def _map(executor: Executor, shard_fn, tasks, owners, progress: bool, desc: str, result: BatchResult) -> None:
    """Map ``shard_fn`` over ``tasks``; ``owners[i] = (assembler, shard index within its sequence)``."""

    def on_result(i, outcome):
        asm, k = owners[i]
        if outcome.ok and outcome.value.skipped:
            result.notes.append(f"{tasks[i].name}: {len(outcome.value.skipped)} unreadable frame(s): "
                                f"{skipped_ranges(outcome.value.skipped)}")
        asm.add(k, outcome.value if outcome.ok else None)

    rep = executor.map(shard_fn, tasks, progress=progress, desc=desc, on_result=on_result)
    result.failed += rep.failure_summary().splitlines() if not rep.ok else []
    result.shards += len(tasks)
    result.wall_s += rep.wall_s


def eval_sequences(paths: list[str | Path], config, perception: str = "gt", seed: int = 0, *,
                   executor: Executor, frames: int | None = None, rule=None,
                   shard_frames: int = DEFAULT_SHARD_FRAMES, progress: bool = True,
                   shard_fn: Callable = perceive_frames) -> BatchResult:
    """Evaluate sequences like ``evaluate_sequence`` + ``merge``, sharded on ``executor``.

    ``frames``: only the first N frames of each sequence. ``shard_fn`` replaces the perceive shard
    function (fault injection in tests).
    """
    from linemark.data.sequence import Sequence
    from linemark.eval.matching import MatchRule

    rule = rule or MatchRule()
    if perception != "net":
        config = dataclasses.replace(config, stitch=False)  # as evaluate_sequence
    job = JobSpec(config, perception, seed, decode_images=perception == "net" or config.stitch, score=True, rule=rule)
    result = BatchResult()
    tasks, owners, asms = [], [], []
    for path in paths:
        seq = Sequence.open(path)
        if not seq.has_ground_truth:
            result.unscored.append(f"{seq.root}: no ground truth (sequence.json field 'has_ground_truth' is false), "
                                   f"cannot score it; 'linemark run' still processes it")
            continue
        n = len(seq) if frames is None else min(frames, len(seq))
        ts = _tasks(str(path), n, job, shard_frames, finish_whole=True)
        asm = _Finished() if ts and ts[0].args[-1] else EvalAssembler(seq.name, seq.bev_spec, config, perception,
                                                                        rule, len(ts))
        asms.append(asm)
        tasks += ts
        owners += [(asm, k) for k in range(len(ts))]
    _map(executor, shard_fn, tasks, owners, progress, "eval shards", result)
    result.evals = [ev for ev in (a.finish() for a in asms) if ev is not None]
    return result


def run_sequence_sharded(path: str | Path, out_dir: str | Path, config, perception: str = "net", seed: int = 0, *,
                         executor: Executor, frames: int | None = None, shard_frames: int = DEFAULT_SHARD_FRAMES,
                         progress: bool = True, shard_fn: Callable = perceive_frames) -> BatchResult:
    """``linemark run`` sharded on ``executor``: writes ``out_dir/frames/*.json`` and ``summary.json``.

    The summary is written even when shards failed (their names and errors in ``failed_shards``).
    """
    from linemark.data.sequence import Sequence

    seq = Sequence.open(path)
    job = JobSpec(config, perception, seed, decode_images=True, score=False)  # `run` always decodes
    n = len(seq) if frames is None else min(frames, len(seq))
    tasks = _tasks(str(path), n, job, shard_frames)
    asm = RunAssembler(seq.name, seq.bev_spec, config, perception, Path(out_dir), len(tasks))
    result = BatchResult()
    _map(executor, shard_fn, tasks, [(asm, k) for k in range(len(tasks))], progress, f"run {seq.name}", result)
    result.summary = asm.write_summary(result.failed)
    return result


def sequence_folder(out: str | Path, count: int, seed: int, preset: str) -> Path:
    """``out`` itself for one sequence, else ``out/<preset>_s<seed>`` for each of ``count``."""
    return Path(out) if count == 1 else Path(out) / f"{preset}_s{seed}"


def generate_shard(out_dir: str, frames: int, seed: int, preset: str, image_size, bev_spec, force: bool):
    """Shard function of ``generate``: one whole sequence, rendered in this worker (one process)."""
    from linemark.data.synth import generate_sequence_with_summary

    return generate_sequence_with_summary(out_dir, frames, seed, preset, image_size, bev_spec, force=force,
                                          progress=False, workers=1)


@dataclass(frozen=True)
class GenerateJob:
    """One sequence to render: into ``folder``, ``frames`` frames of ``preset`` with ``seed``, camera images
    ``image_size`` (W, H), GT masks at ``bev_spec`` (None: the default BEV)."""

    folder: Path
    frames: int
    seed: int
    preset: str
    image_size: tuple[int, int]
    bev_spec: BevSpec | None = None


def generate_sequences(out: str | Path, count: int, seed: int, preset: str, image_size, bev_spec, *,
                       executor: Executor, frames: int = 100, force: bool = False, progress: bool = True,
                       shard_fn: Callable = generate_shard):
    """Render ``count`` sequences with seeds ``seed .. seed+count-1`` (one shard each) on ``executor``.

    Returns ``(BatchResult, [GenerateSummary, ...])`` (summaries of the shards that succeeded, in
    seed order). Workers write the folders themselves: a Ray cluster needs ``out`` on a shared disk.
    """
    from linemark.data.presets import get_preset
    from linemark.errors import ConfigError

    get_preset(preset)  # bad preset: one clear error before starting anything
    if count < 1:
        raise ConfigError(f"--count must be >= 1, got {count}")
    jobs = [GenerateJob(sequence_folder(out, count, seed + k, preset), frames, seed + k, preset, tuple(image_size),
                        bev_spec) for k in range(count)]
    return _generate(jobs, executor, force, progress, shard_fn)


def plan_jobs(plan, root: str | Path) -> tuple[list[tuple[GenerateJob, str]], list[Path]]:
    """The sequences of ``plan`` (:class:`~linemark.scale.plan.SequencePlan`) under ``root`` -> (the jobs still to
    render, in plan order, each with its folder's :func:`~linemark.data.synth.sequence_state`; the folders that
    already hold their sequence, complete and current)."""
    from linemark.data.synth import sequence_state
    from linemark.geometry.bev import BevSpec

    todo, done = [], []
    for ps in plan.sequences:
        job = GenerateJob(Path(root) / ps.name, ps.frames, ps.seed, ps.preset, tuple(ps.image_size),
                          BevSpec() if ps.bev_shape is None else BevSpec().scaled_to(*ps.bev_shape))
        state = sequence_state(job.folder, job.frames, job.seed, job.preset, job.image_size, job.bev_spec)
        if state == "complete":
            done.append(job.folder)
        else:
            todo.append((job, state))
    return todo, done


def generate_plan(plan, root: str | Path, *, executor: Executor, force: bool = False, progress: bool = True,
                  shard_fn: Callable = generate_shard):
    """Render the sequences of ``plan`` into ``root/<name>`` (one shard each) on ``executor``, skipping those
    already there (:func:`plan_jobs`). Returns ``(BatchResult, [GenerateSummary, ...], [skipped folders])``.
    A folder holding another sequence (another seed, or one rendered by other generator code) is refused
    unless ``force``, as by ``linemark generate``."""
    todo, done = plan_jobs(plan, root)
    if not todo:
        return BatchResult(), [], done
    res, summaries = _generate([job for job, _ in todo], executor, force, progress, shard_fn)
    return res, summaries, done


def _generate(jobs: list[GenerateJob], executor: Executor, force: bool, progress: bool, shard_fn: Callable):
    """Map the generate shards of ``jobs`` on ``executor`` -> (BatchResult, summaries of the shards that succeeded,
    in job order)."""
    tasks = [ShardTask(j.folder.name, (str(j.folder), j.frames, j.seed, j.preset, j.image_size, j.bev_spec, force),
                       frames=j.frames) for j in jobs]
    rep = executor.map(shard_fn, tasks, progress=progress, desc="generate")
    res = BatchResult(failed=rep.failure_summary().splitlines() if not rep.ok else [], shards=len(tasks),
                      wall_s=rep.wall_s)
    return res, [o.value for o in rep.outcomes if o.ok]

"""Command-line glue of the executors: the options every batch command shares, and the sharded
bodies of ``linemark run`` and ``linemark eval`` (their own modules call these).

    add_executor_args(parser)           # --executor, --ray-address, --workers, --shard-frames, --retries
    with executor_from_args(args) as ex: ...

``--executor serial`` keeps a command's own in-process loop (the reference the sharded path is tested
against, and the only mode ``run --rerun`` supports, since one Rerun recording is written in order).
"""

from __future__ import annotations

import argparse
import sys

from linemark.errors import ConfigError, ExecutorError
from linemark.scale.executor import Executor, make_executor
from linemark.scale.shards import DEFAULT_SHARD_FRAMES

CLI_EXECUTORS = ("local", "ray", "serial")


def add_executor_args(parser: argparse.ArgumentParser, serial: bool = True, workers: bool = True,
                      shards: bool = True) -> None:
    """Add the executor options (an argument group) to a batch command's parser.

    ``workers`` False leaves out ``--workers`` (for a command that has its own); ``shards`` False
    leaves out ``--shard-frames`` (for a command whose shards are whole sequences).
    """
    g = parser.add_argument_group("execution (docs/scale.md)")
    choices = CLI_EXECUTORS if serial else CLI_EXECUTORS[:2]
    g.add_argument("--executor", choices=choices, default=None,
                   help="local: a process pool sized to the cores (default); ray: Ray tasks on the cluster of "
                        "--ray-address or on a local one" + ("; serial: this process only, no sharding "
                                                             "(the default with run --rerun)" if serial else ""))
    g.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --executor ray: connect to this existing Ray cluster (HOST:PORT, 'auto' or "
                        "ray://HOST:PORT); without it a local cluster is started")
    if workers:
        g.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local pool size, or CPUs of the local Ray cluster (default: the usable cores)")
    if shards:
        g.add_argument("--shard-frames", type=int, default=DEFAULT_SHARD_FRAMES, metavar="N",
                       help=f"frames per shard within a sequence (default {DEFAULT_SHARD_FRAMES}); results do not "
                            f"depend on it")
    g.add_argument("--retries", type=int, default=2, metavar="N",
                   help="retries of a shard that raises or whose worker dies (default 2); bad input is not retried")


def wants_sharded(args) -> bool:
    """Resolve the default executor (``serial`` for ``run --rerun``, else ``local``) into ``args.executor``;
    True when the command should take the sharded path."""
    if getattr(args, "executor", None) is None:
        args.executor = "serial" if getattr(args, "rerun", None) is not None else "local"
    return args.executor != "serial"


def executor_from_args(args) -> Executor:
    """The executor the options ask for (a context manager; ``close()`` stops what it started)."""
    kind = getattr(args, "executor", None) or "local"
    if kind == "serial":
        raise ConfigError("--executor serial has no executor; the command runs in this process")
    if getattr(args, "ray_address", None) and kind != "ray":
        raise ExecutorError(f"--ray-address only makes sense with --executor ray (got --executor {kind})")
    return make_executor(kind, ray_address=getattr(args, "ray_address", None),
                         workers=getattr(args, "pool_workers", getattr(args, "workers", None)),
                         max_retries=getattr(args, "retries", 2))


def _check_model(perception: str) -> None:
    """Load the network once here so a missing/corrupt model is one clear error, not one per shard."""
    if perception == "net":
        from linemark.net.runtime import LineMarkRuntime
        LineMarkRuntime.load(None)


def _report_problems(res) -> None:
    for line in res.notes:
        print(f"note: {line}", file=sys.stderr)
    for line in res.failed:
        print(f"failed: {line}", file=sys.stderr)


def _fail_if_shards_failed(res) -> None:
    if res.failed:
        raise ExecutorError(f"{len(res.failed)} of {res.shards} shard(s) failed ({res.failed[0]}); "
                            f"the other shards' results were written")


def run_command(args) -> int:
    """Body of ``linemark run`` for ``--executor local|ray`` (same files as the serial loop)."""
    from linemark.commands.run import config_from_args
    from linemark.data.sequence import Sequence
    from linemark.scale.batch import run_sequence_sharded

    if args.rerun is not None:
        raise ConfigError("--rerun writes one recording in frame order: use it with --executor serial")
    seq = Sequence.open(args.sequence)
    if args.perception.startswith("gt") and not seq.has_ground_truth:
        raise ConfigError(f"{args.sequence}: perception '{args.perception}' needs ground truth and this sequence has none "
                          f"(sequence.json field 'has_ground_truth'); use --perception net")
    config = config_from_args(args)
    _check_model(args.perception)
    with executor_from_args(args) as ex:
        res = run_sequence_sharded(args.sequence, args.out, config, args.perception, args.seed, executor=ex,
                                   frames=args.frames, shard_frames=args.shard_frames, progress=not args.no_progress)
    s = res.summary
    total = sum(s["stage_ms_mean"].values())
    print(f"{s['frames']} frames -> {args.out}/frames/ ({total:.1f} ms/frame: "
          + ", ".join(f"{k} {v:.1f}" for k, v in s["stage_ms_mean"].items()) + ")")
    print(f"{res.shards} shard(s) on {ex.name} in {res.wall_s:.1f} s ({s['frames'] / max(res.wall_s, 1e-9):.1f} frames/s)")
    if s["skipped"]:
        print(f"skipped {len(s['skipped'])} unreadable frame(s); see summary.json")
    _report_problems(res)
    _fail_if_shards_failed(res)
    return 0


def eval_command(args) -> int:
    """Body of ``linemark eval`` for ``--executor local|ray`` (same report as the serial loop)."""
    from linemark.commands.eval import rule_from_args
    from linemark.commands.run import config_from_args
    from linemark.eval import NoGroundTruthError, format_report, merge, report_json
    from linemark.scale.batch import eval_sequences

    config = config_from_args(args)
    _check_model(args.perception)
    with executor_from_args(args) as ex:
        res = eval_sequences(args.sequences, config, args.perception, args.seed, executor=ex, frames=args.frames,
                             rule=rule_from_args(args), shard_frames=args.shard_frames, progress=not args.no_progress)
    for msg in res.unscored:
        print(f"cannot score: {msg}", file=sys.stderr)
    _report_problems(res)
    if not res.evals:
        if res.failed:
            _fail_if_shards_failed(res)
        raise NoGroundTruthError(f"{args.sequences[0]}: no sequence with ground truth to score")
    ev = merge(res.evals) if len(res.evals) > 1 else res.evals[0]
    d = report_json(ev)
    d["unscored"] = res.unscored
    if res.failed:
        d["failed_shards"] = res.failed
    print(format_report(d))
    print(f"{res.shards} shard(s) on {ex.name}: {ev.frames} frames in {res.wall_s:.1f} s "
          f"({ev.frames / max(res.wall_s, 1e-9):.1f} frames/s)")
    from linemark.commands.eval import write_outputs

    write_outputs(ev, d, args)
    _fail_if_shards_failed(res)
    return 0


def generate_command(args, size, spec) -> int:
    """Body of ``linemark generate --count K`` / ``--executor local|ray``: one shard per sequence."""
    from linemark.scale.batch import generate_sequences

    args.pool_workers = None  # generate's own --workers means render processes per sequence
    with executor_from_args(args) as ex:
        res, summaries = generate_sequences(args.out, args.count, args.seed, args.preset, size, spec,
                                            force=args.force, executor=ex, progress=not args.quiet,
                                            frames=args.frames)
    for s in summaries:
        print(f"wrote {s.frames} frames to {s.path}  (world built in {s.build_s:.1f} s; "
              f"{s.lines} polylines, {s.boxes} vehicle boxes)")
    print(f"{len(summaries)} sequence(s) of {size[0]}x{size[1]} x 4 cameras on {ex.name} in {res.wall_s:.1f} s")
    _report_problems(res)
    _fail_if_shards_failed(res)
    return 0

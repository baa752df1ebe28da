"""Data-set scale: batch ``generate`` / ``run`` / ``eval`` sharded over a local process pool or Ray.

See ``docs/scale.md``. Library use::

    from linemark.scale import make_executor, eval_sequences
    with make_executor("ray", ray_address="auto") as ex:
        res = eval_sequences(paths, config, "gt", executor=ex)
"""

from linemark.scale.batch import BatchResult, eval_sequences, generate_sequences, run_sequence_sharded
from linemark.scale.executor import (
    Executor,
    LocalExecutor,
    RayExecutor,
    RunReport,
    ShardOutcome,
    ShardTask,
    make_executor,
    report_frames,
)
from linemark.scale.shards import FrameRange, plan_frame_shards, split_frames

__all__ = ["BatchResult", "Executor", "FrameRange", "LocalExecutor", "RayExecutor", "RunReport", "ShardOutcome",
           "ShardTask", "eval_sequences", "generate_sequences", "make_executor", "plan_frame_shards", "report_frames",
           "run_sequence_sharded", "split_frames"]

"""The ordered filter and the assemblers, in process: shard arrival order does not matter."""

from __future__ import annotations

import dataclasses

import pytest
from _scale_helpers import serial_eval_report, without_timings

from linemark.data.sequence import Sequence
from linemark.eval import report_json
from linemark.eval.matching import MatchRule
from linemark.pipeline import PipelineConfig
from linemark.scale.jobs import FinishedEval, JobSpec, perceive_frames
from linemark.scale.merge import EvalAssembler, RunAssembler, skipped_ranges
from linemark.scale.shards import split_frames

CONFIG = PipelineConfig()
JOB = JobSpec(dataclasses.replace(CONFIG, stitch=False), "gt-noisy", 0, decode_images=False, score=True, rule=MatchRule())


@pytest.fixture(scope="module")
def shard_outputs(synth_seqs):
    path = synth_seqs[0]
    parts = split_frames(len(Sequence.open(path)), 6, 0)
    return path, [perceive_frames(path, a, b, JOB) for _, a, b in parts]


def _assembler(path, n):
    seq = Sequence.open(path)
    return EvalAssembler(seq.name, seq.bev_spec, JOB.config, "gt-noisy", MatchRule(), n)


def test_reverse_arrival_equals_serial(shard_outputs):
    path, outs = shard_outputs
    asm = _assembler(path, len(outs))
    for k in reversed(range(len(outs))):
        assert not asm.filter.done
        asm.add(k, outs[k])
    assert asm.filter.done
    assert without_timings(report_json(asm.finish())) == serial_eval_report([path], CONFIG)


def test_finish_in_worker_equals_serial(synth_seqs):
    path = synth_seqs[1]
    fin = perceive_frames(path, 0, 20, JOB, True)
    assert isinstance(fin, FinishedEval) and fin.skipped == []
    assert without_timings(report_json(fin.ev)) == serial_eval_report([path], CONFIG)


def test_failed_shard_leaves_a_gap(shard_outputs, tmp_path):
    path, outs = shard_outputs
    seq = Sequence.open(path)
    asm = RunAssembler(seq.name, seq.bev_spec, CONFIG, "gt-noisy", tmp_path, len(outs))
    asm.add(1, None)           # shard 1 failed for good
    for k in (0, *range(2, len(outs))):
        asm.add(k, outs[k])
    assert asm.filter.done
    assert asm.done == 20 - (outs[1].stop - outs[1].start)
    written = sorted(p.name for p in (tmp_path / "frames").glob("*.json"))
    assert f"{outs[1].start:06d}.json" not in written and len(written) == asm.done
    s = asm.write_summary(["shard x failed"])
    assert s["failed_shards"] == ["shard x failed"] and s["frames"] == asm.done


def test_finish_before_all_shards_is_a_bug(shard_outputs):
    path, outs = shard_outputs
    asm = _assembler(path, len(outs))
    asm.add(0, outs[0])
    with pytest.raises(RuntimeError, match="before every shard"):
        asm.finish()


def test_skipped_ranges():
    assert skipped_ranges([(9, "x"), (3, "a"), (4, "b")]) == "3-4, 9"


def test_the_filter_runs_with_the_worker_pipeline_s_resolved_backend_config(shard_outputs):
    # the workers' pipelines resolve the perception's calibrations (linemark.pipeline.resolve_config: a network's
    # car bias share); the driver's own config leaves them None, so its filter must take the shards' config
    from linemark.backend import BackendConfig

    path, outs = shard_outputs
    assert outs[0].config == dataclasses.replace(JOB.config, filtering=False)   # (the noisy oracle has no calibrations)
    mine = BackendConfig(car_bias_share=0.4)
    asm = _assembler(path, len(outs))
    assert asm.filter.tracker is None                         # built from the first shard in frame order
    asm.add(1, dataclasses.replace(outs[1], config=dataclasses.replace(outs[1].config, backend=BackendConfig(car_bias_share=0.9))))
    assert asm.filter.tracker is None
    asm.add(0, dataclasses.replace(outs[0], config=dataclasses.replace(outs[0].config, backend=mine)))
    assert asm.filter.tracker.config is mine
    assert asm.filter.resolved.filtering == JOB.config.filtering     # (the workers' pipelines do not filter)


def test_the_run_summary_holds_the_resolved_config(shard_outputs, tmp_path):
    from linemark.backend import BackendConfig

    path, outs = shard_outputs
    seq = Sequence.open(path)
    asm = RunAssembler(seq.name, seq.bev_spec, CONFIG, "gt-noisy", tmp_path, len(outs))
    assert asm.summary()["config"]["backend"]["car_bias_share"] is None        # nothing perceived yet: the command's
    resolved = dataclasses.replace(outs[0].config, backend=BackendConfig(car_bias_share=0.4))
    asm.add(0, dataclasses.replace(outs[0], config=resolved))
    d = asm.summary()["config"]
    assert d["backend"]["car_bias_share"] == 0.4 and d["filtering"] == CONFIG.filtering

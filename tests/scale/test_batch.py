"""Sharded run/eval on the local pool: identical to the serial commands, faults, corrupt frames."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from _scale_helpers import run_outputs, serial_eval_report, without_timings

from linemark.cli import main
from linemark.errors import ConfigError
from linemark.eval import merge, report_json
from linemark.pipeline import PipelineConfig
from linemark.scale.batch import eval_sequences, generate_sequences, run_sequence_sharded
from linemark.scale.chaos import FailFirst
from linemark.scale.executor import LocalExecutor
from linemark.scale.jobs import perceive_frames, shard_key

CONFIG = PipelineConfig()


def _sharded_report(res) -> dict:
    return without_timings(report_json(merge(res.evals) if len(res.evals) > 1 else res.evals[0]))


@pytest.fixture(scope="module")
def serial_report(synth_seqs):
    return serial_eval_report(synth_seqs, CONFIG)


@pytest.fixture(scope="module")
def pool():
    with LocalExecutor(workers=2, max_retries=2) as ex:
        yield ex


@pytest.mark.parametrize("shard_frames", [10, pytest.param(7, marks=pytest.mark.slow), 500])
def test_eval_equals_serial_for_any_shard_size(synth_seqs, serial_report, pool, shard_frames):
    res = eval_sequences(synth_seqs, CONFIG, "gt-noisy", executor=pool, shard_frames=shard_frames, progress=False)
    assert res.failed == [] and res.notes == []
    assert res.frames == 3 * 20
    assert _sharded_report(res) == serial_report
    assert serial_report["lines"]["parking"]["detections"] > 0  # something was actually scored


@pytest.mark.parametrize("mode", ["kill", pytest.param("raise", marks=pytest.mark.slow)])
def test_eval_survives_a_killed_worker(synth_seqs, serial_report, pool, tmp_path, mode):
    target = f"{Path(synth_seqs[0]).name}[10:20]"
    fn = FailFirst(perceive_frames, target=target, marker_dir=str(tmp_path), mode=mode, times=1, key=shard_key)
    res = eval_sequences(synth_seqs, CONFIG, "gt-noisy", executor=pool, shard_frames=10, progress=False, shard_fn=fn)
    assert fn.attempts_seen() == 2
    assert res.failed == []
    assert _sharded_report(res) == serial_report


def test_run_cli_writes_the_serial_files(synth_seqs, tmp_path):
    seq = synth_seqs[0]
    a, b = tmp_path / "serial", tmp_path / "local"
    common = ["--perception", "gt", "--no-progress"]
    assert main(["run", seq, "--out", str(a), "--executor", "serial", *common]) == 0
    assert main(["run", seq, "--out", str(b), "--shard-frames", "10", "--workers", "2", *common]) == 0
    sa, fa = run_outputs(a)
    sb, fb = run_outputs(b)
    assert sa == sb and sa["frames"] == 20
    assert list(fa) == list(fb) == [f"{i:06d}.json" for i in range(20)]
    assert fa == fb
    assert any(f["filtered_lines"] for f in fa.values())


@pytest.fixture
def corrupt_seq(synth_seqs, tmp_path):
    """A copy of a sequence with frames 12 and 13 of the front camera overwritten by garbage."""
    dst = tmp_path / "corrupt"
    shutil.copytree(synth_seqs[0], dst)
    for i in (12, 13):
        (next((dst / "images" / "front").glob(f"{i:06d}.*"))).write_bytes(b"not an image at all")
    return dst


def test_run_corrupt_middle_reports_its_shard_only(corrupt_seq, pool, tmp_path, capsys):
    res = run_sequence_sharded(corrupt_seq, tmp_path / "out", CONFIG, "gt", executor=pool, shard_frames=10,
                               progress=False)
    assert res.failed == []
    assert res.notes == ["corrupt[10:20]: 2 unreadable frame(s): 12-13"]
    s, frames = run_outputs(tmp_path / "out")
    assert s["frames"] == 18 and len(s["skipped"]) == 2
    assert s["skipped"][0].startswith("frame 12: ") and "front" in s["skipped"][0]
    assert sorted(frames) == [f"{i:06d}.json" for i in range(20) if i not in (12, 13)]
    # the same as the serial command on the same corrupt copy
    assert main(["run", str(corrupt_seq), "--out", str(tmp_path / "ser"), "--executor", "serial", "--perception", "gt",
                 "--no-progress"]) == 0
    assert run_outputs(tmp_path / "ser") == (s, frames)


def test_shard_that_keeps_failing_is_named_and_the_rest_written(synth_seqs, tmp_path):
    seq = synth_seqs[0]
    target = f"{Path(seq).name}[0:10]"
    fn = FailFirst(perceive_frames, target=target, marker_dir=str(tmp_path / "m"), mode="raise", times=99, key=shard_key)
    with LocalExecutor(workers=2, max_retries=1) as ex:
        res = run_sequence_sharded(seq, tmp_path / "out", CONFIG, "gt", executor=ex, shard_frames=10,
                                   progress=False, shard_fn=fn)
    assert len(res.failed) == 1
    assert res.failed[0].startswith(f"shard {target} failed after 2 attempt(s): InjectedFault")
    s, frames = run_outputs(tmp_path / "out")
    assert s["failed_shards"] == res.failed
    assert sorted(frames) == [f"{i:06d}.json" for i in range(10, 20)]


def test_cli_exit_code_when_a_shard_fails(corrupt_seq, tmp_path, capsys):
    # A sequence whose header is broken fails before any shard starts, with the file named.
    (Path(corrupt_seq) / "sequence.json").write_text("{not json")
    assert main(["eval", str(corrupt_seq), "--perception", "gt", "--no-progress"]) == 2
    assert "sequence.json" in capsys.readouterr().err


def test_generate_bad_input(tmp_path, pool):
    with pytest.raises(ConfigError, match="preset"):
        generate_sequences(tmp_path, 2, 0, "no-such-preset", (128, 96), None, executor=pool)
    with pytest.raises(ConfigError, match="--count"):
        generate_sequences(tmp_path, 0, 0, "default", (128, 96), None, executor=pool)


def test_rerun_needs_serial(synth_seqs, tmp_path, capsys):
    rc = main(["run", synth_seqs[2], "--out", str(tmp_path / "o"), "--rerun", str(tmp_path / "x.rrd"),
               "--executor", "local", "--perception", "gt", "--no-progress"])
    assert rc == 2 and "--executor serial" in capsys.readouterr().err

"""``--executor ray`` on a real local cluster (num_cpus=2): the same numbers as local, faults, bad address."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

from _scale_helpers import serial_eval_report, without_timings

from linemark.cli import main
from linemark.eval import merge, report_json
from linemark.pipeline import PipelineConfig
from linemark.scale.batch import eval_sequences
from linemark.scale.chaos import FailFirst
from linemark.scale.executor import RayExecutor
from linemark.scale.jobs import perceive_frames, shard_key


def _eval_json(seqs, tmp_path: Path, *extra: str) -> dict:
    out = tmp_path / f"eval_{len(list(tmp_path.iterdir()))}.json"
    assert main(["eval", *seqs, "--perception", "gt-noisy", "--shard-frames", "10", "--no-progress",
                 "--json", str(out), *extra]) == 0
    return without_timings(json.loads(out.read_text()))


def test_eval_ray_equals_local(synth_seqs, ray_cluster, tmp_path):
    on_ray = _eval_json(synth_seqs, tmp_path, "--executor", "ray")
    on_local = _eval_json(synth_seqs, tmp_path, "--executor", "local", "--workers", "2")
    assert on_ray == on_local
    assert on_ray["frames"] == 60 and on_ray["lines"]["parking"]["detections"] > 0
    assert on_ray == _eval_json(synth_seqs, tmp_path, "--executor", "serial")


def test_ray_worker_killed_mid_run(synth_seqs, ray_cluster, tmp_path):
    config = PipelineConfig()
    target = f"{Path(synth_seqs[1]).name}[0:10]"
    fn = FailFirst(perceive_frames, target=target, marker_dir=str(tmp_path), mode="kill", times=1, key=shard_key)
    with RayExecutor(max_retries=2) as ex:
        res = eval_sequences(synth_seqs, config, "gt-noisy", executor=ex, shard_frames=10, progress=False, shard_fn=fn)
    assert fn.attempts_seen() == 2  # killed once, retried by Ray
    assert res.failed == []
    assert without_timings(report_json(merge(res.evals))) == serial_eval_report(synth_seqs, config)


def test_unreachable_ray_address_cli(synth_seqs):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "linemark.cli", "eval", synth_seqs[2], "--perception", "gt",
                           "--executor", "ray", "--ray-address", f"127.0.0.1:{port}", "--no-progress"],
                          capture_output=True, text=True, timeout=60)
    assert time.monotonic() - t0 < 30
    assert proc.returncode == 2
    assert f"error: --ray-address: cannot reach a Ray cluster at 127.0.0.1:{port}" in proc.stderr


def test_ray_address_needs_ray_executor(synth_seqs, capsys):
    assert main(["eval", synth_seqs[2], "--perception", "gt", "--ray-address", "10.0.0.1:6379", "--no-progress"]) == 2
    assert "--ray-address only makes sense with --executor ray" in capsys.readouterr().err

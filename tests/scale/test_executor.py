"""LocalExecutor and RayExecutor on toy shard functions: order, retries, killed workers, bad input."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from linemark.errors import ExecutorError
from linemark.scale.chaos import FailFirst
from linemark.scale.executor import LocalExecutor, RayExecutor, ShardTask, make_executor
from linemark.scale.shards import split_frames

TASKS = [ShardTask(f"n{i}", (i,), frames=i) for i in range(6)]
EXPECTED = [math.factorial(i) for i in range(6)]


def _executor(kind, ray_cluster=None, **kw):
    return LocalExecutor(workers=2, **kw) if kind == "local" else RayExecutor(**kw)


@pytest.fixture(params=["local", pytest.param("ray", marks=pytest.mark.slow)])
def kind(request):
    if request.param == "ray":
        request.getfixturevalue("ray_cluster")
    return request.param


def test_values_in_task_order(kind):
    with _executor(kind) as ex:
        rep = ex.map(math.factorial, TASKS, progress=True)
    assert rep.ok and rep.values() == EXPECTED and rep.executor == kind
    assert [o.name for o in rep.outcomes] == [t.name for t in TASKS]


@pytest.mark.parametrize("mode", ["raise", "kill"])
def test_shard_failing_once_is_retried(kind, mode, tmp_path):
    fn = FailFirst(math.factorial, target="3", marker_dir=str(tmp_path), mode=mode, times=1)
    with _executor(kind, max_retries=2) as ex:
        rep = ex.map(fn, TASKS, progress=False)
    assert rep.ok, rep.failure_summary()
    assert rep.values() == EXPECTED
    assert fn.attempts_seen() == 2
    if kind == "local":
        assert rep.outcomes[3].attempts == 2 and rep.outcomes[2].attempts == 1


def test_shard_that_keeps_failing_is_reported_by_name(kind, tmp_path):
    fn = FailFirst(math.factorial, target="4", marker_dir=str(tmp_path), mode="kill", times=99)
    with _executor(kind, max_retries=1) as ex:
        rep = ex.map(fn, TASKS, progress=False)
    assert not rep.ok
    assert [o.name for o in rep.failed] == ["n4"]
    assert fn.attempts_seen() == 2  # first try + one retry
    assert [o.value for o in rep.outcomes if o.ok] == [EXPECTED[i] for i in (0, 1, 2, 3, 5)]
    summary = rep.failure_summary()
    assert summary.startswith("shard n4 failed") and "\n" not in summary
    with pytest.raises(ExecutorError, match="n4"):
        rep.values()


def test_user_error_is_not_retried(kind):
    # split_frames(10, 0, 5) raises ConfigError (a LineMarkError): bad input, retrying cannot help.
    tasks = [ShardTask("good", (10, 5, 0)), ShardTask("bad", (10, 0, 5))]
    with _executor(kind, max_retries=3) as ex:
        rep = ex.map(split_frames, tasks, progress=False)
    assert rep.outcomes[0].ok and rep.outcomes[0].value == [(0, 0, 5), (5, 5, 10)]
    bad = rep.outcomes[1]
    assert not bad.ok and bad.attempts == 1
    assert bad.error.startswith("ConfigError: --shard-frames must be >= 1")


def test_worker_exit_is_retried_locally(tmp_path):
    fn = FailFirst(math.factorial, target="5", marker_dir=str(tmp_path), mode="exit", times=2)
    seen = []
    with LocalExecutor(workers=2, max_retries=2) as ex:
        rep = ex.map(fn, TASKS, progress=False, on_result=lambda i, o: seen.append((i, o.value)))
    assert rep.ok and rep.outcomes[5].attempts == 3
    assert sorted(seen) == list(enumerate(EXPECTED))   # values went to the callback ...
    assert all(o.value is None for o in rep.outcomes)  # ... and are not kept twice


def test_worker_that_dies_unseen_by_wait_keeps_its_shard(tmp_path, monkeypatch):
    # A worker can die after ``wait`` returned for another one (CI saw it once: "executor finished without
    # an outcome for task(s) [4]"). Make that the rule: while a live worker has something to say, ``wait``
    # reports only that one (the executor waits on [connections..., sentinels...] of its busy workers).
    import multiprocessing.connection as mpc

    import linemark.scale.executor as ex_mod

    def first_connection_only(objs, timeout=None):
        time.sleep(0.2)   # let every busy worker answer or die first
        ready = mpc.wait(objs, timeout)
        n = len(objs) // 2
        live = [objs[k] for k in range(n) if objs[k] in ready and objs[k + n] not in ready]
        return live[:1] or ready

    monkeypatch.setattr(ex_mod, "wait", first_connection_only)
    fn = FailFirst(math.factorial, target="4", marker_dir=str(tmp_path), mode="kill", times=99)
    with LocalExecutor(workers=2, max_retries=1) as ex:
        rep = ex.map(fn, TASKS, progress=False)
    assert [o.ok for o in rep.outcomes] == [True, True, True, True, False, True]
    assert rep.outcomes[4].attempts == 2 and "worker process died" in rep.outcomes[4].error
    assert [o.value for o in rep.outcomes if o.ok] == [EXPECTED[i] for i in (0, 1, 2, 3, 5)]


def test_bug_keeps_traceback_out_of_the_one_line_error(tmp_path):
    with LocalExecutor(workers=1, max_retries=0) as ex:
        rep = ex.map(math.factorial, [ShardTask("neg", (-1,))], progress=False)
    assert rep.failed[0].error == "ValueError: factorial() not defined for negative values"


def test_bad_settings():
    with pytest.raises(ExecutorError, match="workers"):
        LocalExecutor(workers=0)
    with pytest.raises(ExecutorError, match="unknown executor 'dask'"):
        make_executor("dask")
    with pytest.raises(ExecutorError, match="--ray-address only"):
        make_executor("local", ray_address="10.0.0.1:6379")


def _connect_in_subprocess(address: str, timeout_s: float) -> tuple[subprocess.CompletedProcess, float]:
    code = textwrap.dedent(f"""
        import sys
        from linemark.errors import ExecutorError
        from linemark.scale.executor import RayExecutor
        try:
            RayExecutor(address={address!r}, connect_timeout_s={timeout_s})
        except ExecutorError as exc:
            print(exc); sys.exit(2)
        sys.exit(0)
    """)
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    return proc, time.monotonic() - t0


def test_unreachable_ray_address_fails_fast():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there now
    proc, dt = _connect_in_subprocess(f"127.0.0.1:{port}", 20)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert f"cannot reach a Ray cluster at 127.0.0.1:{port}" in proc.stdout
    assert dt < 30


@pytest.mark.slow
def test_silent_ray_address_times_out():
    """Something accepts TCP but never speaks Ray: a clear error after the timeout, no hang."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns = []
    threading.Thread(target=lambda: [conns.append(srv.accept()) for _ in range(64)], daemon=True).start()
    proc, dt = _connect_in_subprocess(f"127.0.0.1:{srv.getsockname()[1]}", 6)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "127.0.0.1" in proc.stdout and ("within 6 s" in proc.stdout or "cannot connect" in proc.stdout)
    assert dt < 30
    srv.close()

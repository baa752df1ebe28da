"""Executors: run a picklable shard function over many shards, with retries, on a local pool or on Ray.

Every batch command (``generate``, ``run``, ``eval``) cuts its work into named shards
(:mod:`linemark.scale.shards`), hands ``fn`` and the shard tasks to an :class:`Executor`, and merges
the outcomes in shard order (:mod:`linemark.scale.merge`). Both executors give the same outcomes for
the same tasks; only where the work runs differs.

Failure model (the same for both executors):
  * a shard function that raises a :class:`~linemark.errors.LineMarkError` (bad input: a corrupt
    frame, a missing file) fails at once and is **not** retried, since retrying cannot fix the input;
  * any other exception, or the death of the worker process (``os._exit``, SIGKILL, OOM), is retried
    up to ``max_retries`` times (on Ray: Ray task retries);
  * a shard that keeps failing comes back as a failed :class:`ShardOutcome` with its name and its
    error; the other shards' results are still returned, so callers write them.

Progress: one tqdm bar over shards and one over frames. Shard functions may call
:func:`report_frames` as they go; the local pool forwards those counts live, Ray counts a shard's
frames when it finishes.
"""

from __future__ import annotations

import abc
import multiprocessing as mp
import os
import socket
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from tqdm import tqdm

from linemark.errors import ExecutorError, LineMarkError

EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class ShardTask:
    """One unit of work: ``fn(*args)`` under a human-readable ``name`` (e.g. ``lot_003[500:1000]``).

    ``frames`` is how many output frames the shard produces (for the frame progress bar only).
    """

    name: str
    args: tuple
    frames: int = 0


@dataclass(frozen=True)
class ShardOutcome:
    """What came back for one shard: ``value`` if it succeeded, else ``error`` (one line).

    ``attempts`` is how many times it ran (``None`` where the engine does not say, i.e. Ray successes).
    """

    name: str
    value: Any = None
    error: str | None = None
    attempts: int | None = 1

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass(frozen=True)
class RunReport:
    """Outcomes of one :meth:`Executor.map`, in the order of the tasks given."""

    outcomes: tuple[ShardOutcome, ...]
    executor: str
    wall_s: float

    @property
    def ok(self) -> bool:
        return all(o.ok for o in self.outcomes)

    @property
    def failed(self) -> list[ShardOutcome]:
        return [o for o in self.outcomes if not o.ok]

    def values(self) -> list[Any]:
        """Values of all shards in task order; raises :class:`ExecutorError` if any shard failed."""
        if not self.ok:
            raise ExecutorError(self.failure_summary())
        return [o.value for o in self.outcomes]

    def failure_summary(self) -> str:
        """One line per failed shard: ``shard NAME failed after N attempt(s): ERROR``."""
        lines = []
        for o in self.failed:
            n = "" if o.attempts is None else f" after {o.attempts} attempt(s)"
            lines.append(f"shard {o.name} failed{n}: {o.error}")
        return "\n".join(lines)


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def default_workers() -> int:
    """Cores this process may use (the affinity mask, not the machine's core count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


# --- progress from inside shard functions -------------------------------------------------------------

_progress_conn: Connection | None = None


def report_frames(n: int = 1) -> None:
    """Tell the driver that ``n`` more frames of the current shard are done (no-op outside a local worker)."""
    if _progress_conn is not None and n:
        try:
            _progress_conn.send(("progress", int(n)))
        except (BrokenPipeError, OSError):
            pass


class Executor(abc.ABC):
    """Runs ``fn(*task.args)`` for every task; subclasses decide where. Use as a context manager."""

    name: str = "executor"

    def __init__(self, max_retries: int = 2) -> None:
        if max_retries < 0:
            raise ExecutorError(f"max_retries must be >= 0, got {max_retries}")
        self.max_retries = int(max_retries)

    @abc.abstractmethod
    def map(self, fn: Callable[..., Any], tasks: Sequence[ShardTask], *, progress: bool = True,
            desc: str = "shards", on_result: Callable[[int, ShardOutcome], None] | None = None) -> RunReport:
        """Run all tasks; never raises for a failing shard (see :class:`RunReport`).

        ``on_result(i, outcome)`` is called in this process as soon as task ``i`` has settled (done,
        or failed for good), in completion order; with it the report keeps no values (the callback
        consumed them), so a driver can stream results of any size to disk.
        """

    def close(self) -> None:  # noqa: B027 - a no-op default is right for executors that hold nothing
        """Release workers / the cluster connection this executor started."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Bars:
    """The two progress bars (shards, frames); all no-ops when ``enabled`` is False."""

    def __init__(self, tasks: Sequence[ShardTask], enabled: bool, desc: str) -> None:
        self.enabled = enabled and len(tasks) > 0
        total_frames = sum(t.frames for t in tasks)
        self.shards = tqdm(total=len(tasks), desc=desc, unit="shard", disable=not self.enabled, position=0)
        self.frames = tqdm(total=total_frames, desc="frames", unit="frame",
                           disable=not (self.enabled and total_frames), position=1)
        self.live = [0] * len(tasks)  # frames reported so far by the running attempt of each task

    def progress(self, i: int, n: int) -> None:
        self.live[i] += n
        self.frames.update(n)

    def attempt_failed(self, i: int) -> None:
        if self.live[i]:
            self.frames.update(-self.live[i])
            self.live[i] = 0

    def finished(self, i: int, task: ShardTask, ok: bool) -> None:
        if ok:
            self.frames.update(task.frames - self.live[i])
            self.live[i] = task.frames
        self.shards.update(1)

    def close(self) -> None:
        self.frames.close()
        self.shards.close()


class _Results:
    """Outcome slots of one map; hands each outcome to ``on_result`` (then keeps it without its value)."""

    def __init__(self, n: int, on_result) -> None:
        self._slots: list[ShardOutcome | None] = [None] * n
        self._on_result = on_result

    def __getitem__(self, i: int) -> ShardOutcome | None:
        return self._slots[i]

    def __setitem__(self, i: int, outcome: ShardOutcome) -> None:
        if self._on_result is not None:
            self._on_result(i, outcome)
            outcome = ShardOutcome(outcome.name, None, outcome.error, outcome.attempts)
        self._slots[i] = outcome

    def outcomes(self) -> tuple[ShardOutcome, ...]:
        missing = [i for i, o in enumerate(self._slots) if o is None]
        if missing:  # pragma: no cover - a bug in an executor loop
            raise RuntimeError(f"executor finished without an outcome for task(s) {missing}")
        return tuple(self._slots)  # type: ignore[arg-type]


# --- local process pool --------------------------------------------------------------------------------


def _worker_main(conn: Connection) -> None:
    """Loop of one pool process: receive ``(i, fn, args)``, send back ``("done", i, ok, value_or_error)``."""
    global _progress_conn
    _progress_conn = conn
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        i, fn, args = msg
        try:
            value = fn(*args)
            reply = ("done", i, "ok", value)
        except LineMarkError as exc:
            reply = ("done", i, "user", _one_line(exc))
        except Exception as exc:  # noqa: BLE001 - any shard bug becomes a retried failure
            reply = ("done", i, "error", _one_line(exc) + "\n" + traceback.format_exc(limit=5))
        try:
            conn.send(reply)
        except Exception as exc:  # unpicklable result
            conn.send(("done", i, "error", f"result of shard could not be sent back: {_one_line(exc)}"))


class _Worker:
    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.task: int | None = None
        self.dead = False

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=2)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout=2)
        self.conn.close()


#: Modules the local pool's fork server imports before forking workers (the batch commands' shard code).
DEFAULT_PRELOAD = ("linemark.scale.jobs", "linemark.pipeline", "linemark.eval.report", "linemark.data.sequence",
                   "linemark.data.synth")


class LocalExecutor(Executor):
    """A pool of ``workers`` processes on this machine (default: the usable cores).

    Each worker runs one shard at a time, so the driver always knows which shard a dead worker was
    running; the dead worker is replaced and the shard retried. Processes come from the
    ``forkserver`` start method (no fork of a threaded parent) and live for one :meth:`map`.
    """

    name = "local"

    def __init__(self, workers: int | None = None, max_retries: int = 2,
                 preload: Sequence[str] = DEFAULT_PRELOAD) -> None:
        super().__init__(max_retries)
        self.workers = default_workers() if workers is None else int(workers)
        if self.workers < 1:
            raise ExecutorError(f"workers must be >= 1, got {workers}")
        method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        self._ctx = mp.get_context(method)
        if method == "forkserver":
            # Imported once in the fork server, so each worker (and each replacement of a dead one)
            # starts in milliseconds instead of re-importing scipy/cv2/filterpy for seconds.
            self._ctx.set_forkserver_preload(list(preload))

    def map(self, fn, tasks, *, progress=True, desc="shards", on_result=None) -> RunReport:
        t0 = time.perf_counter()
        tasks = list(tasks)
        results = _Results(len(tasks), on_result)
        attempts = [0] * len(tasks)
        queue: deque[int] = deque(range(len(tasks)))
        bars = _Bars(tasks, progress, desc)
        pool: list[_Worker] = []
        try:
            while queue or any(w.task is not None for w in pool):
                # Keep the pool full while work is waiting.
                idle = [w for w in pool if w.task is None]
                while queue and (idle or len(pool) < min(self.workers, len(tasks))):
                    w = idle.pop() if idle else None
                    if w is None:
                        w = _Worker(self._ctx)
                        pool.append(w)
                    i = queue.popleft()
                    attempts[i] += 1
                    bars.live[i] = 0
                    w.task = i
                    try:
                        w.conn.send((i, fn, tasks[i].args))
                    except OSError:  # the worker died while idle: replace it, this was no attempt
                        w.task, w.dead = None, True
                        attempts[i] -= 1
                        queue.appendleft(i)
                        pool.remove(w)
                        w.conn.close()
                        continue
                    except Exception as exc:  # unpicklable fn/args: a bug, do not retry
                        w.task = None
                        results[i] = ShardOutcome(tasks[i].name, error=f"cannot send shard to worker: {_one_line(exc)}",
                                                  attempts=attempts[i])
                        bars.finished(i, tasks[i], ok=False)
                busy = [w for w in pool if w.task is not None]
                if not busy:
                    continue
                ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy])
                for w in busy:
                    i = w.task
                    assert i is not None
                    died = False
                    # (a worker that died after ``wait`` returned is not in ``ready``: look at it now, or
                    # the removal below would drop it with its shard still assigned)
                    if w.conn in ready or w.proc.sentinel in ready or not w.proc.is_alive():
                        try:
                            while w.conn.poll():
                                msg = w.conn.recv()
                                if msg[0] == "progress":
                                    bars.progress(i, msg[1])
                                    continue
                                _, _, status, payload = msg
                                w.task = None
                                self._settle(i, tasks, status, payload, attempts, results, queue, bars)
                                break
                        except (EOFError, OSError):
                            died = True
                        if w.task is not None and not w.proc.is_alive():
                            died = True
                    if died:
                        w.dead = True
                    if died and w.task is not None:
                        w.proc.join(timeout=1)
                        code = w.proc.exitcode
                        w.task = None
                        self._settle(i, tasks, "error", f"worker process died (exit code {code})",
                                     attempts, results, queue, bars)
                # Replace dead workers (they are rebuilt on demand by the fill loop above); a worker
                # still holding a shard is settled first, by the loop above on the next round.
                for w in [w for w in pool if w.task is None and (w.dead or not w.proc.is_alive())]:
                    w.conn.close()
                    pool.remove(w)
        finally:
            for w in pool:
                w.stop()
            bars.close()
        return RunReport(results.outcomes(), self.name, time.perf_counter() - t0)

    def _settle(self, i, tasks, status, payload, attempts, results, queue, bars) -> None:
        task = tasks[i]
        if status == "ok":
            results[i] = ShardOutcome(task.name, value=payload, attempts=attempts[i])
            bars.finished(i, task, ok=True)
            return
        bars.attempt_failed(i)
        if status == "error" and attempts[i] <= self.max_retries:
            queue.append(i)
            return
        error = payload.splitlines()[0] if payload else "unknown error"
        results[i] = ShardOutcome(task.name, error=error, attempts=attempts[i])
        bars.finished(i, task, ok=False)


# --- Ray ------------------------------------------------------------------------------------------------


class _UserFailure:
    """A :class:`LineMarkError` returned (not raised) from a Ray task, so that Ray does not retry it."""

    def __init__(self, message: str) -> None:
        self.message = message


def _ray_call(fn, args):
    try:
        return fn(*args)
    except LineMarkError as exc:
        return _UserFailure(_one_line(exc))


def _check_reachable(address: str, timeout_s: float) -> None:
    """Fail fast on ``host:port`` nobody listens on (Ray itself would retry for minutes)."""
    if address in ("auto", "local") or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ExecutorError(f"--ray-address: '{address}' is not HOST:PORT (or 'auto', or ray://HOST:PORT)")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ExecutorError(f"--ray-address: cannot reach a Ray cluster at {address} ({exc})") from None


def connect_ray(address: str | None = None, num_cpus: int | None = None, timeout_s: float = 25.0) -> bool:
    """Connect to the cluster at ``address`` or start a local one; returns True if this call started it.

    Reuses an already initialised Ray (e.g. a test fixture's cluster). ``ray.init`` runs in a daemon
    thread so that an address that accepts TCP but never answers as Ray fails after ``timeout_s``
    with :class:`ExecutorError` instead of hanging.
    """
    try:
        import ray
    except ImportError:
        raise ExecutorError("--executor ray needs Ray: pip install 'linemark[ray]'") from None
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    if not address:
        # A local cluster cannot hang on the network, and it must be started from this thread: its
        # processes die with the thread that spawned them (PR_SET_PDEATHSIG).
        try:
            ray.init(num_cpus=num_cpus or default_workers(), **kwargs)
        except Exception as exc:  # noqa: BLE001
            raise ExecutorError(f"--executor ray: cannot start a local Ray cluster: {_one_line(exc)}") from None
        return True
    _check_reachable(address, timeout_s=min(5.0, timeout_s))
    box: dict[str, BaseException | bool] = {}

    def _init() -> None:
        try:
            ray.init(address=address, **kwargs)
            box["ok"] = True
        except BaseException as exc:  # noqa: BLE001 - re-raised below in the caller's thread
            box["err"] = exc

    th = threading.Thread(target=_init, name="ray-init", daemon=True)
    th.start()
    th.join(timeout_s)
    where = f"at {address}"
    if th.is_alive():
        raise ExecutorError(f"--ray-address: no answer from a Ray cluster {where} within {timeout_s:.0f} s")
    if "err" in box:
        raise ExecutorError(f"--ray-address: cannot connect to Ray {where}: {_one_line(box['err'])}")  # type: ignore[arg-type]
    return True


class RayExecutor(Executor):
    """Shards as Ray tasks (``num_cpus=1`` each) with ``max_retries`` task retries.

    ``address=None`` starts a local cluster with ``num_cpus`` (default: the usable cores) unless Ray
    is already initialised in this process; :meth:`close` shuts down only a cluster this object started.
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None, max_retries: int = 2,
                 connect_timeout_s: float = 25.0) -> None:
        super().__init__(max_retries)
        self.address = address
        self._owns = connect_ray(address, num_cpus, connect_timeout_s)

    def map(self, fn, tasks, *, progress=True, desc="shards", on_result=None) -> RunReport:
        import ray
        from ray.exceptions import RayError, RayTaskError

        t0 = time.perf_counter()
        tasks = list(tasks)
        remote = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=True)(_ray_call)
        fn_ref = ray.put(fn)
        refs = {remote.options(name=t.name).remote(fn_ref, t.args): i for i, t in enumerate(tasks)}
        results = _Results(len(tasks), on_result)
        bars = _Bars(tasks, progress, desc)
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = refs[ref]
                    task = tasks[i]
                    try:
                        value = ray.get(ref)
                        if isinstance(value, _UserFailure):
                            results[i] = ShardOutcome(task.name, error=value.message, attempts=1)
                        else:
                            results[i] = ShardOutcome(task.name, value=value, attempts=None)
                    except RayTaskError as exc:
                        cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                        results[i] = ShardOutcome(task.name, error=_one_line(cause).splitlines()[0][:500],
                                                  attempts=self.max_retries + 1)
                    except RayError as exc:  # worker crashed / node died, retries exhausted
                        results[i] = ShardOutcome(task.name, error=_one_line(exc)[:500],
                                                  attempts=self.max_retries + 1)
                    bars.finished(i, task, ok=results[i].ok)  # type: ignore[union-attr]
        finally:
            bars.close()
        return RunReport(results.outcomes(), self.name, time.perf_counter() - t0)

    def close(self) -> None:
        if self._owns:
            import ray

            ray.shutdown()
            self._owns = False


def make_executor(kind: str = "local", *, ray_address: str | None = None, workers: int | None = None,
                  max_retries: int = 2) -> Executor:
    """``"local"`` -> :class:`LocalExecutor`, ``"ray"`` -> :class:`RayExecutor` (``workers`` = its num_cpus)."""
    if kind == "local":
        if ray_address:
            raise ExecutorError("--ray-address only makes sense with --executor ray")
        return LocalExecutor(workers=workers, max_retries=max_retries)
    if kind == "ray":
        return RayExecutor(address=ray_address, num_cpus=workers, max_retries=max_retries)
    raise ExecutorError(f"--executor: unknown executor '{kind}' (choose from {', '.join(EXECUTORS)})")

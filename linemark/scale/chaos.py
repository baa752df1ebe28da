"""Fault injection for the executors: make a chosen shard raise, or kill its worker, the first N times.

Used by the fault tests and by ``benchmarks/soak_run.py --chaos``. The state ("how many times has this
shard failed already") lives in marker files in a folder shared by the driver and the workers, so it
survives the death of the worker process, which is the point.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MODES = ("raise", "kill", "exit")


class InjectedFault(RuntimeError):
    """The exception raised by :class:`FailFirst` in ``raise`` mode (a plain bug, so it is retried)."""


@dataclass(frozen=True)
class FailFirst:
    """Wrap ``fn``: the call whose ``key(*args)`` equals ``target`` fails its first ``times`` attempts.

    ``mode``: ``"raise"`` raises :class:`InjectedFault`; ``"kill"`` sends SIGKILL to the worker
    process itself; ``"exit"`` calls ``os._exit(13)``. ``key`` defaults to ``str(args[0])``.
    Picklable as long as ``fn`` and ``key`` are module-level functions.
    """

    fn: Callable[..., Any]
    target: str
    marker_dir: str
    mode: str = "raise"
    times: int = 1
    key: Callable[..., str] | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"FailFirst.mode must be one of {MODES}, got {self.mode!r}")

    def _count_attempt(self) -> int:
        d = Path(self.marker_dir)
        d.mkdir(parents=True, exist_ok=True)
        safe = "".join(c if c.isalnum() else "_" for c in self.target)
        n = 0
        while True:  # O_EXCL files: one per attempt, race-free across processes
            try:
                fd = os.open(d / f"{safe}.{n}", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
                os.close(fd)
                return n
            except FileExistsError:
                n += 1

    def __call__(self, *args: Any) -> Any:
        k = self.key(*args) if self.key else str(args[0]) if args else ""
        if k == self.target and self._count_attempt() < self.times:
            if self.mode == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            if self.mode == "exit":
                os._exit(13)
            raise InjectedFault(f"injected fault in shard {self.target}")
        return self.fn(*args)

    def attempts_seen(self) -> int:
        """How many attempts of the target shard reached the wrapper so far."""
        d = Path(self.marker_dir)
        safe = "".join(c if c.isalnum() else "_" for c in self.target)
        return len(list(d.glob(f"{safe}.*"))) if d.is_dir() else 0


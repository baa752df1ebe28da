"""The studio's Rerun recording (per session) and Rerun's own web viewer served on localhost.

The recording holds, for both runs (A and B), per frame: the largest Kalman inconsistency sigma
(``curves/sigma/<run>``), the slope and intercept errors against ground truth (``curves/dC0/<run>``,
``curves/dC1/<run>``, the library's dC0 = |slope error|, dC1 = |intercept error|), the number of rejected lines, and per line track the sigma of every filtered
line (``tracks/<run>/<track>/sigma``). Time line: ``frame`` (sequence index). The default blueprint
shows the sigma and dC0/dC1 curves as three time-series views.

The recording is written per studio session (:func:`session_recording_path`): the app rewrites it,
atomically, whenever every run is complete for its current parameters, so the file on disk always
holds the newest complete pair of runs, with or without the viewer.

The viewer (:class:`RerunViewer`) is the Rerun CLI bundled with rerun-sdk, started as a child process
with ``--serve-web --bind 127.0.0.1``: its gRPC proxy and its web viewer (offline, from the wheel)
listen on this machine only. (``rr.serve_grpc`` and ``rr.serve_web_viewer`` take no bind address and
listen on every interface.) The studio connects a recording stream to the proxy and logs the curves.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

log = logging.getLogger("linemark_studio.rerun")

CURVES = ("sigma", "dC0", "dC1", "rejected")


def blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/curves/sigma", name="sigma (max per frame), A vs B"),
            rrb.TimeSeriesView(origin="/curves/dC0", name="dC0 = |slope error| vs GT (px/px)"),
            rrb.TimeSeriesView(origin="/curves/dC1", name="dC1 = |intercept error| vs GT (BEV px)"),
        ),
        collapse_panels=True,
    )


def log_runs(rec, app) -> dict[str, int]:
    """Log the curves of every run of ``app`` into the recording stream ``rec``; returns frames per run."""
    import rerun as rr

    counts = {}
    for run in app.worker.run_names:
        m = app.metrics(run)
        results = app.worker.results(run)
        for r in results:
            i = r.index
            rec.set_time("frame", sequence=i)
            for key in CURVES:
                v = m[key][i]
                if np.isfinite(v):
                    rec.log(f"curves/{key}/{run}", rr.Scalars(float(v)))
            fl = r.filtered_lines
            for k in range(len(fl)):
                if np.isfinite(fl.sigma[k]) and fl.track_id[k] >= 0:
                    rec.log(f"tracks/{run}/{int(fl.track_id[k])}/sigma", rr.Scalars(float(fl.sigma[k])))
        counts[run] = len(results)
    return counts


def write_recording(app, path: str | Path) -> Path:
    """Write the session recording (both runs) to ``path`` (.rrd) and return it."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("linemark_studio", recording_id=f"studio-{app.source.name}")
    tmp = path.with_name(f".{path.name}.tmp")
    rec.save(tmp, default_blueprint=blueprint())
    log_runs(rec, app)
    rec.flush()
    rec.disconnect()
    tmp.replace(path)
    return path


def session_recording_path(app) -> Path:
    """The .rrd of this studio session (one per app start and sequence) under ``app.rerun_dir``."""
    return app.rerun_dir / f"{app.source.name}-{app.session_stamp}.rrd"


def runs_complete(app) -> bool:
    n = len(app.source)
    return n > 0 and all(app.worker.progress(r) >= n for r in app.worker.run_names)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, proc: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the Rerun viewer exited with {proc.returncode} before listening")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise RuntimeError(f"the Rerun viewer did not listen on 127.0.0.1:{port} within {timeout_s:.0f} s")


class RerunViewer:
    """Rerun's web viewer and gRPC proxy in a child process bound to 127.0.0.1, and the studio's
    recording stream connected to it. ``url`` opens the viewer on the studio's stream."""

    def __init__(self, log_path: Path | None = None, timeout_s: float = 30.0):
        import rerun as rr

        self.grpc_port, self.web_port = _free_port(), _free_port()
        cmd = [sys.executable, "-m", "rerun_cli", "--serve-web", "--bind", "127.0.0.1", "--port", str(self.grpc_port),
               "--web-viewer-port", str(self.web_port), "--hide-welcome-screen"]
        out = open(log_path, "ab") if log_path else subprocess.DEVNULL  # noqa: SIM115 (closed below)
        try:
            # (its own process group: ``python -m rerun_cli`` runs the viewer binary as a child of its own, which
            # a signal to the wrapper alone would leave running and listening)
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                         env={**os.environ, "TELEMETRY_ENABLED": "false"}, start_new_session=True)
        finally:
            if log_path:
                out.close()  # the child holds its own copy of the descriptor
        try:
            _wait_listening(self.grpc_port, self.proc, timeout_s)
            _wait_listening(self.web_port, self.proc, timeout_s)
        except Exception:
            self.close()
            raise
        atexit.register(self.close)  # never leave the child listening after the studio's process ends
        self.grpc_url = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
        self.rec = rr.RecordingStream("linemark_studio", recording_id=f"studio-live-{time.strftime('%Y%m%d-%H%M%S')}")
        self.rec.connect_grpc(self.grpc_url, default_blueprint=blueprint())

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.web_port}/?url={self.grpc_url}"

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        """Stop the viewer: its whole process group (the wrapper and the binary it runs), SIGTERM then, after
        5 s, SIGKILL. The recording stream is flushed and disconnected first: a stream left connected to a
        stopped viewer fails its final flush at exit ("gRPC connection severed")."""
        rec = getattr(self, "rec", None)
        if rec is not None:
            self.rec = None
            if self.alive():
                with contextlib.suppress(Exception):    # (a viewer that stops on its own mid-flush)
                    rec.flush()
            rec.disconnect()
        pgid = self.proc.pid
        self.proc.poll()
        if not _group_alive(pgid):
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):    # (it may have ended just now)
            os.killpg(pgid, signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            self.proc.poll()                 # (reaps the wrapper: a zombie would still count as the group's)
            if not _group_alive(pgid):
                return
            time.sleep(0.05)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)


def _group_alive(pgid: int) -> bool:
    """Whether any process of the group ``pgid`` is left."""
    try:
        os.killpg(pgid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    return True


def open_rerun(app, wait_s: float = 300.0) -> str:
    """Finish both runs (up to ``wait_s``), write the session recording, start the viewer (once) and
    log the runs into it; returns a message."""
    deadline = time.monotonic() + wait_s
    n = len(app.source)
    for run in app.worker.run_names:
        app.worker.want(f"rerun-{run}", n - 1)
    for run in app.worker.run_names:
        app.worker.wait_for(run, n - 1, timeout=max(0.0, deadline - time.monotonic()))
    for run in app.worker.run_names:
        app.worker.forget(f"rerun-{run}")
    path = app.write_session_recording()
    if app._rerun is None or not app._rerun.alive():
        app._rerun = RerunViewer(log_path=app.rerun_dir / "viewer.log")
    viewer = app._rerun
    log_runs(viewer.rec, app)
    viewer.rec.flush()
    app.rerun_url = viewer.url
    for s in list(app.sessions.values()):
        s.post("refresh", ["gui"])
    return f"recording {path.name} written; Rerun viewer at {app.rerun_url}"


def read_curves(path: str | Path) -> dict[str, dict[int, float]]:
    """Read a recording back: entity path -> {frame: value} of every scalar series (for tests/tools)."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[int, float]] = {}
    for ch in RrdReader(str(path)).stream():
        rb = ch.to_record_batch()
        names = rb.schema.names
        if "frame" not in names or "Scalars:scalars" not in names:
            continue
        frames = rb.column("frame").to_pylist()
        vals = rb.column("Scalars:scalars").to_pylist()
        d = out.setdefault(str(ch.entity_path), {})
        for f, v in zip(frames, vals, strict=True):
            if v:
                d[int(f)] = float(v[0])
    return out


def read_blueprint_views(path: str | Path) -> list[tuple[str, str]]:
    """The views of a recording's default blueprint: [(view class, space origin)] (for tests/tools)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    out: list[tuple[str, str]] = []
    for store in reader.blueprints():
        for ch in reader.stream(store=store):
            rb = ch.to_record_batch()
            names = rb.schema.names
            if "ViewBlueprint:class_identifier" in names and "ViewBlueprint:space_origin" in names:
                for cls, origin in zip(rb.column("ViewBlueprint:class_identifier").to_pylist(),
                                       rb.column("ViewBlueprint:space_origin").to_pylist(), strict=True):
                    if cls and origin:
                        out.append((str(cls[0]), str(origin[0])))
    return out

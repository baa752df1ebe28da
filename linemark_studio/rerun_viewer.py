"""The studio's Rerun recording (per session) and Rerun's own web viewer served on localhost.

The recording holds, for both runs (A and B), per frame: the largest Kalman inconsistency sigma
(``curves/sigma/<run>``), the slope and intercept errors against ground truth (``curves/dC0/<run>``,
``curves/dC1/<run>``, the library's dC0 = |slope error|, dC1 = |intercept error|), the number of rejected lines, and per line track the sigma of every filtered
line (``tracks/<run>/<track>/sigma``). Time line: ``frame`` (sequence index). The default blueprint
shows the sigma and dC0/dC1 curves as three time-series views.

Served with ``rr.serve_grpc`` (the bundled gRPC server buffering the recording) and
``rr.serve_web_viewer`` (the bundled web viewer, offline), both on this machine.
"""

from __future__ import annotations

import logging
import socket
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


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_rerun(app, wait_s: float = 300.0) -> str:
    """Finish both runs (up to ``wait_s``), write the recording, serve it and the web viewer; returns a message."""
    import rerun as rr

    deadline = time.monotonic() + wait_s
    n = len(app.source)
    for run in app.worker.run_names:
        app.worker.want(f"rerun-{run}", n - 1)
    for run in app.worker.run_names:
        app.worker.wait_for(run, n - 1, timeout=max(0.0, deadline - time.monotonic()))
    for run in app.worker.run_names:
        app.worker.forget(f"rerun-{run}")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = write_recording(app, app.rerun_dir / f"{app.source.name}-{stamp}.rrd")
    app.rerun_path = path
    if app._rerun is None:
        rec = rr.RecordingStream("linemark_studio", recording_id=f"studio-live-{stamp}")
        grpc_port = _free_port()
        grpc_url = rec.serve_grpc(grpc_port=grpc_port, default_blueprint=blueprint())
        web_port = _free_port()
        rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc_url)
        app._rerun = (rec, grpc_url, web_port)
    rec, grpc_url, web_port = app._rerun
    log_runs(rec, app)
    rec.flush()
    app.rerun_url = f"http://127.0.0.1:{web_port}/?url={grpc_url}"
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

"""LineMark Studio: the viser web app for annotators, engineers and reviewers (issue 8).

``linemark-studio [SEQ ...] [--annotations DIR] [--root DIR] [--host 127.0.0.1] [--port 8080]``

:class:`StudioApp` owns what all clients share: the open sequence, the label store, the pipeline
worker, the parameters of the two runs and the Rerun recording. Each browser tab gets a
:class:`~linemark_studio.session.ClientSession`. Slow work started from the UI (export, import,
opening a sequence, writing the Rerun recording) runs on one app task thread, never in a callback.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import viser

from annotations import LabelSchema, SchemaError, load_schema
from linemark.errors import LineMarkError
from linemark_studio.labels_store import LabelStore
from linemark_studio.metrics import run_metrics
from linemark_studio.runner import StudioParams, make_runner
from linemark_studio.session import ClientSession
from linemark_studio.source import SequenceSource, SourceError, check_sequence_path, demo_sequence_path
from linemark_studio.worker import PipelineWorker

log = logging.getLogger("linemark_studio")

DEFAULT_RUNS = {"A": StudioParams(filtering=True), "B": StudioParams(filtering=False)}


class StudioApp:
    """The server-side app. ``url`` is where it listens; ``stop()`` ends it."""

    def __init__(self, source: SequenceSource, *, annotations_root: str | Path, roots: list[Path] | None = None,
                 schema: LabelSchema | None = None, host: str = "127.0.0.1", port: int = 8080,
                 runs: dict[str, StudioParams] | None = None, worker_enabled: bool = True,
                 rerun_dir: str | Path | None = None, make_runner_fn=make_runner,
                 profile_json: str | Path | None = None):
        self.schema = schema or load_schema()
        self.roots = [Path(r) for r in (roots or [])]
        self.annotations_root = Path(annotations_root)
        self.rerun_dir = Path(rerun_dir) if rerun_dir else self.annotations_root / "_rerun"
        self.messages: list[str] = []
        self.sessions: dict[int, ClientSession] = {}
        self._params_panels: list = []
        self._tasks = ThreadPoolExecutor(max_workers=1, thread_name_prefix="studio-task")
        self._metrics_cache: dict[str, tuple[tuple, dict]] = {}
        self._segments_cache: dict[tuple[int, int], list] = {}
        self._make_runner = make_runner_fn
        self._runs = dict(runs or DEFAULT_RUNS)
        self.worker_enabled = worker_enabled
        self.rerun_url: str | None = None
        self.rerun_path: Path | None = None  # this session's recording, once written
        self.session_stamp = time.strftime("%Y%m%d-%H%M%S")
        self._rerun = None  # the RerunViewer child process, once opened
        self._recorded: tuple | None = None  # the runs (source, parameters) the recording on disk holds
        self._record_lock = threading.Lock()
        self._lock = threading.RLock()
        self.profile_path: Path | None = None
        self.profile_doc: dict | None = None
        if profile_json:
            self.load_profile(profile_json)
        self._attach(source)
        self.server = viser.ViserServer(host=host, port=port, label="LineMark Studio", verbose=False)
        self.host = host
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    # ------------------------------------------------------------- sequence, store, worker
    def _attach(self, source: SequenceSource) -> None:
        self.source = source
        self.store = LabelStore(self.annotations_root, source.name, self.schema, source.bev_spec, len(source))
        self.store.add_listener(self._on_labels)
        for msg in self.store.errors().values():
            self.message(msg)
        for msg in source.report:
            self.message(msg)
        self.worker = PipelineWorker(source, self._runs, self._make_runner)
        self.worker.add_listener(self._on_result)
        if self.worker_enabled:
            self.worker.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def message(self, text: str) -> None:
        """An app-level message (bad input, conflicts): logged and shown in every client's status."""
        log.warning("%s", text)
        with self._lock:
            self.messages.append(text)
            del self.messages[:-20]

    def stop(self) -> None:
        for s in list(self.sessions.values()):
            s.close()
        if self._rerun is not None:
            self._rerun.close()
        self.worker.stop()
        self._tasks.shutdown(wait=False, cancel_futures=True)
        self.server.stop()

    # ------------------------------------------------------------- clients
    def _on_connect(self, client) -> None:
        self.sessions[client.client_id] = ClientSession(self, client)

    def _on_disconnect(self, client) -> None:
        s = self.sessions.pop(client.client_id, None)
        if s is not None:
            s.close()
            self.worker.forget(s.cid)
            self._params_panels = [p for p in self._params_panels if p.owner is not s]

    def _on_labels(self, frame: int, labels, origin: str) -> None:
        for s in list(self.sessions.values()):
            s.post("labels_changed", frame, origin)

    def _on_result(self, run: str, frame: int) -> None:
        for s in list(self.sessions.values()):
            s.post("result", run, frame)
        if frame == len(self.source) - 1 and self._recording_stale():
            self._tasks.submit(self._auto_record)

    # ------------------------------------------------------------- the session's Rerun recording
    def _runs_key(self) -> tuple:
        return (id(self.source), tuple((r, self.worker.params(r)) for r in self.worker.run_names))

    def _recording_stale(self) -> bool:
        """Every run is complete for its current parameters and the recording on disk holds other runs."""
        from linemark_studio.rerun_viewer import runs_complete

        return runs_complete(self) and self._runs_key() != self._recorded

    def write_session_recording(self) -> Path:
        """Write (atomically replace) this session's recording with the runs as they are now."""
        from linemark_studio.rerun_viewer import session_recording_path, write_recording

        with self._record_lock:
            key = self._runs_key()
            path = write_recording(self, session_recording_path(self))
            self.rerun_path, self._recorded = path, key
            return path

    def _auto_record(self) -> None:
        """Task thread: every run is complete for its current parameters -> refresh the recording."""
        try:
            if self._recording_stale():  # again: the parameters may have changed since it was queued
                path = self.write_session_recording()
                log.info("Rerun recording %s written (runs %s)", path, ", ".join(self.worker.run_names))
        except Exception as exc:  # a full disk must not take the app down; say it
            log.exception("writing the Rerun recording failed")
            self.message(f"{self.rerun_dir}: Rerun recording not written ({type(exc).__name__}: {exc})")

    # ------------------------------------------------------------- parameters
    def register_params_panel(self, panel) -> None:
        self._params_panels.append(panel)

    def post_params(self, run: str, **changes) -> None:
        """Change the parameters of ``run`` (shared by all clients): the worker re-runs it."""
        p = self.worker.params(run)
        if "lambda_index" in changes:
            i, v = changes.pop("lambda_index")
            lam = list(p.lambdas)
            lam[i] = v
            changes["lambdas"] = tuple(lam)
        new = replace(p, **changes)
        if new == p:
            return
        self.worker.set_params(run, new)
        for panel in list(self._params_panels):
            if panel.run == run:
                try:
                    panel.sync(new)
                except Exception:
                    pass
        for s in list(self.sessions.values()):
            s.post("refresh", ["frame", "gui"])

    def metrics(self, run: str) -> dict:
        """Per-frame metric arrays of ``run`` (see :func:`metrics.run_metrics`), updated incrementally:
        results arrive in frame order, so only the frames computed since the last call are scored."""
        with self._lock:
            key = (self.worker.params(run), id(self.source))
            done = self.worker.progress(run)
            hit = self._metrics_cache.get(run)
            if hit is None or hit[0] != key or hit[2] > done:
                hit = (key, None, 0)
            _, arrays, upto = hit
            if arrays is not None and upto == done:
                return arrays
            new = self.worker.results(run)[upto:done]
            arrays = run_metrics(new, lambda i: self.source.view(i).gt, self.source.bev_spec, len(self.source),
                                 out=None if arrays is None else {k: v.copy() for k, v in arrays.items()},
                                 segments=self._gt_segments)
            self._metrics_cache[run] = (key, arrays, upto + len(new))
            return arrays

    def _gt_segments(self, frame: int):
        """The GT segments of ``frame`` for matching (cached per sequence: both runs and every re-run
        score against them)."""
        key = (id(self.source), int(frame))
        seg = self._segments_cache.get(key)
        if seg is None:
            from linemark_studio.metrics import gt_segments_of

            seg = self._segments_cache[key] = gt_segments_of(self.source.view(frame).gt, self.source.bev_spec,
                                                              self.source.visibility)
        return seg

    # ------------------------------------------------------------- tasks (off the callbacks)
    def _task(self, session, title: str, fn) -> None:
        def run():
            try:
                msg = fn()
                if msg:
                    session.notify(title, msg, "green")
            except LineMarkError as exc:
                self.message(str(exc))
                session.notify(title, str(exc), "red")
            except Exception as exc:
                log.exception("%s failed", title)
                session.notify(title, f"{type(exc).__name__}: {exc}", "red")

        self._tasks.submit(run)

    def _export_dir(self, folder: str) -> Path:
        p = Path(folder)
        if ".." in p.parts:
            raise SourceError(f"{folder}: export folder must not contain '..'")
        return p if p.is_absolute() else self.annotations_root / p

    def post_export(self, session, folder: str) -> None:
        from linemark_studio.exports import export_all

        self._task(session, "Export", lambda: export_all(self.store, self.source, self._export_dir(folder)))

    def post_import(self, session, folder: str) -> None:
        from linemark_studio.exports import import_all

        self._task(session, "Import", lambda: import_all(self.store, self.source, self._export_dir(folder)))

    def post_open(self, session, path: str) -> None:
        def do():
            folder = check_sequence_path(path, self.roots)
            src = SequenceSource.open(folder)
            self.open_source(src)
            return f"opened {src.name} ({len(src)} frames)"

        self._task(session, "Open sequence", do)

    def open_source(self, source: SequenceSource) -> None:
        old = self.worker
        old.stop()
        self._runs = {r: old.params(r) for r in old.run_names}
        self._metrics_cache.clear()
        self._segments_cache.clear()
        self._attach(source)
        for s in list(self.sessions.values()):
            s.post("sequence_opened")

    def post_rerun(self, session) -> None:
        from linemark_studio.rerun_viewer import open_rerun

        self._task(session, "Rerun", lambda: open_rerun(self))

    def load_profile(self, path: str | Path) -> None:
        """Read a profiler JSON (``linemark profile --json``); a bad file is reported, not fatal."""
        import json

        p = Path(path)
        try:
            doc = json.loads(p.read_text())
            if not isinstance(doc, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            self.message(f"{p}: profiler JSON unreadable ({exc}); simulated table not shown")
            return
        self.profile_path, self.profile_doc = p, doc

    def simulated_820a_markdown(self) -> str:
        """The Profile tab's simulated table (cached; rebuilt when a profile JSON is loaded)."""
        from linemark_studio.profiler_panel import simulated_markdown

        key = id(self.profile_doc)
        if getattr(self, "_sim_md", (None, None))[0] != key:
            md = simulated_markdown(self.profile_doc, str(self.profile_path)) if self.profile_doc is not None \
                else simulated_markdown()
            self._sim_md = (key, md)
        return self._sim_md[1]

    def post_simulate(self, session) -> None:
        """Run ``linemark profile --no-measure --sim 820a`` (minutes) on the task thread, then show it."""
        def do():
            from linemark.cli import main as cli_main

            out = self.annotations_root / "_profile" / "profile_820a.json"
            session.notify("Profile", "running the 820A simulation (this takes minutes)...")
            rc = cli_main(["profile", "--no-measure", "--sim", "820a", "--json", str(out), "--quiet"])
            if rc != 0:
                raise SourceError(f"linemark profile exited with {rc}")
            self.load_profile(out)
            for s in list(self.sessions.values()):
                s.post("refresh", ["gui"])
            return f"simulated table written to {out}"

        self._task(session, "Profile", do)


# ------------------------------------------------------------------ command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="linemark-studio",
        description="LineMark Studio: inspect, annotate and compare line-landmark detection on surround-view "
                    "sequences in the browser (viser). With no SEQ it opens the built-in demo sequence.",
        epilog="Keys: N/P (PageDown/PageUp) step frames, space plays, 1-4 pick the class, Ctrl+Z/Ctrl+Y undo/redo, "
               "Enter finishes a line, Del deletes the selection, L/V/B/X/R pick the tool. Ctrl+K lists every command.")
    p.add_argument("sequences", nargs="*", metavar="SEQ",
                   help="sequence folder(s); the first is opened, all are roots for opening from the UI")
    p.add_argument("--annotations", metavar="DIR", default="linemark-labels",
                   help="folder of the label files, one subfolder per sequence (default: ./linemark-labels)")
    p.add_argument("--root", metavar="DIR", action="append", default=[],
                   help="extra folder whose sequences may be opened from the UI (repeatable)")
    p.add_argument("--schema", metavar="PATH", default=None, help="label schema JSON (default: the packaged one)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if busy)")
    p.add_argument("--perception", choices=("auto", "net", "gt", "gt-noisy"), default="auto",
                   help="perception of the live pipeline: the shipped network, the ground-truth oracle (gt), "
                        "the oracle with seeded noise (gt-noisy), or auto (network if present, else gt)")
    p.add_argument("--profile", metavar="FILE", default=None,
                   help="profiler JSON (linemark profile --sim 820a --json FILE) for the Profile tab's simulated table")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    schema_msg = None
    try:
        schema = load_schema(args.schema)
    except SchemaError as exc:  # a bad custom schema must not stop the studio: say so, use the packaged one
        schema_msg = f"{exc} — using the packaged schema instead"
        log.error("%s", schema_msg)
        schema = load_schema()
    try:
        roots = [Path(r).resolve() for r in args.root]
        if args.sequences:
            first = Path(args.sequences[0]).resolve()
            roots += [Path(s).resolve() for s in args.sequences]
        else:
            print("no sequence given: opening the built-in demo (made on first use)", file=sys.stderr)
            first = demo_sequence_path().resolve()
            roots.append(first)
        source = SequenceSource.open(first)
        runs = {k: replace(v, perception=args.perception) for k, v in DEFAULT_RUNS.items()}
        app = StudioApp(source, annotations_root=args.annotations, roots=roots, schema=schema, host=args.host,
                        port=args.port, runs=runs, profile_json=args.profile)
    except LineMarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if schema_msg:
        app.message(schema_msg)
    print(f"LineMark Studio on {source.name} ({len(source)} frames): {app.url}", flush=True)
    print(f"labels: {app.store.folder}", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        print("stopping", file=sys.stderr)
    finally:
        app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())

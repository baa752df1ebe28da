"""One browser tab: its per-client state (frame, view, tool, selection, undo stack), its panels, and
the one thread that turns intents into label edits and view updates.

Callbacks (viser runs them in a thread pool) only post intents to :attr:`ClientSession.q`; the
session thread applies them in order, collects what became dirty, and redraws once inside
``client.atomic()``. Shared state (labels, pipeline results, parameters) lives in the app.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from linemark.geometry.rig import CAMERA_ORDER, CameraName
from linemark_studio import labels as L
from linemark_studio.draw import BoardDrawer
from linemark_studio.history import History
from linemark_studio.layout import BoardLayout, ray_hit_z0, top_down_camera
from linemark_studio.timeline import frame_scores, next_flagged_frame, shown_rate, worst_frame
from linemark_studio.views_bev import Overlays

log = logging.getLogger("linemark_studio.session")

VIEWS = ("board", "bev", "compare", "3d")


@dataclass
class ClientState:
    """What differs between clients: the frame, view, overlays, tool and selection."""

    frame: int = 0
    playing: bool = False
    view: str = "board"
    run: str = "A"
    overlays: Overlays = field(default_factory=Overlays)
    tool: str = "line"
    type_id: int = 1
    drawing: str | None = None          # id of the line being drawn with the line tool
    sel_line: str | None = None
    sel_vertex: int | None = None
    sel_box: str | None = None
    drag: dict | None = None            # in-flight drag (tool, ids, start) -> preview only until 'end'


class ClientSession:
    """Per-client controller. ``app`` is the :class:`~linemark_studio.app.StudioApp`."""

    def __init__(self, app, client):
        self.app = app
        self.client = client
        self.cid = str(client.client_id)
        self.state = ClientState()
        self.history = History()
        self.q: queue.Queue = queue.Queue()
        self.step_ms: list[float] = []      # server time from a frame-step intent to the flushed views
        self.step_cpu_ms: list[float] = []  # CPU time of this session thread for those redraws
        self.frames_shown: list[tuple[float, int]] = []
        self.last_error: str | None = None
        self.remote_edit: str | None = None  # the last label edit another client made on this frame
        self._alive = True
        self._next_tick = 0.0
        self._waiting_for: int | None = None  # the frame playback waits for the pipeline to compute
        self.layout = BoardLayout.make(app.source.bev_spec.size_wh, app.source.display_size)
        # Nothing in the studio needs shadows; with viser's default they cost the browser three cascaded
        # 1024x1024 shadow-map passes per rendered frame, which a software-GL client feels at every frame.
        client.scene.configure_default_lights(enabled=True, cast_shadow=False)
        self.drawer = BoardDrawer(self)
        from linemark_studio.panels import build_panels

        self.panels = build_panels(self)
        self._aspect = None
        self.camera_target: tuple | None = None  # (position, look_at) last asked of the client

        self.camera_reported: tuple | None = None  # (time, position, look_at) last reported by the client

        @client.camera.on_update
        def _(cam):
            self.camera_reported = (time.time(), np.array(cam.position), np.array(cam.look_at))
            a = cam.aspect
            if a and (self._aspect is None or abs(a - self._aspect) > 0.01 * self._aspect):
                self.post("camera")

        self._thread = threading.Thread(target=self._loop, name=f"studio-client-{self.cid}", daemon=True)
        self._thread.start()
        self.post("goto", 0)
        self.post("camera")

    # ------------------------------------------------------------- intents
    def post(self, kind: str, *args) -> None:
        self.q.put((kind, args, time.perf_counter()))

    def close(self) -> None:
        self._alive = False
        self.q.put(("stop", (), 0.0))

    def _loop(self) -> None:
        while self._alive:
            timeout = max(0.0, self._next_tick - time.perf_counter()) if self.state.playing else 0.5
            dirty: set[str] = set()
            t_first = None
            idle = not self.state.playing or self._next_tick - time.perf_counter() > 0.015
            if self.q.empty() and idle:
                try:  # idle: compose the next frame so that stepping/playing to it costs only the upload
                    if self.drawer.prefetch():
                        continue
                except Exception:
                    log.exception("prefetch failed")
            try:
                item = self.q.get(timeout=timeout)
            except queue.Empty:
                item = None
            items = [] if item is None else [item]
            while True:  # coalesce everything already queued into one redraw
                try:
                    items.append(self.q.get_nowait())
                except queue.Empty:
                    break
            if self.state.playing and time.perf_counter() >= self._next_tick:
                items.append(("tick", (), time.perf_counter()))
            for kind, args, t in items:
                if kind == "stop":
                    return
                try:
                    d = self._handle(kind, *args)
                except L.ConflictError as exc:
                    self.notify("Conflict", str(exc), "red")
                    d = {"labels"}
                except Exception as exc:  # keep the tab alive; say what failed
                    from linemark.errors import LineMarkError

                    if not isinstance(exc, LineMarkError):
                        log.exception("intent %s failed", kind)
                    self.notify("Error", str(exc), "red")
                    d = {"labels"}
                if d:
                    dirty |= d
                    if kind in ("goto", "step", "tick") and t_first is None:
                        t_first = t
            if dirty and self._alive:
                cpu0 = time.thread_time()
                try:
                    self.drawer.redraw(dirty)
                except Exception:
                    if not self._alive:
                        return
                    log.exception("redraw failed")
                if t_first is not None:
                    self.step_ms.append((time.perf_counter() - t_first) * 1e3)
                    self.step_cpu_ms.append((time.thread_time() - cpu0) * 1e3)
                    self.frames_shown.append((time.perf_counter(), self.state.frame))
                    for hist in (self.step_ms, self.step_cpu_ms, self.frames_shown):
                        if len(hist) > 20000:      # a long session keeps the last 10 000 (benchmarks read a few)
                            del hist[:10000]

    def play_rate(self) -> float | None:
        """Frames shown per second lately (see :func:`~linemark_studio.timeline.shown_rate`)."""
        return shown_rate([t for t, _ in self.frames_shown[-200:]], time.perf_counter())

    def notify(self, title: str, body: str, color: str = "blue") -> None:
        log.warning("[client %s] %s: %s", self.cid, title, body)
        self.last_error = body if color == "red" else self.last_error
        try:
            self.client.add_notification(title, body, auto_close_seconds=8.0, color=color)
        except Exception:
            pass

    # ------------------------------------------------------------- navigation
    def _goto(self, frame: int) -> set[str]:
        n = len(self.app.source)
        frame = int(np.clip(frame, 0, n - 1))
        st = self.state
        if frame != st.frame:
            st.drawing = None
            st.sel_line = st.sel_vertex = st.sel_box = None
            st.drag = None
        st.frame = frame
        self._want(frame)
        return {"frame"}

    def _want(self, frame: int) -> None:
        """Tell the worker what this client waits for: the shown run, or both runs in the compare view."""
        self.app.worker.want(self.cid, frame, None if self.state.view == "compare" else self.state.run)

    def result(self, run: str | None = None):
        return self.app.worker.result(run or self.state.run, self.state.frame)

    # ------------------------------------------------------------- the intent handler
    def _handle(self, kind: str, *a) -> set[str]:
        st = self.state
        app = self.app
        if kind == "goto":
            return self._goto(a[0])
        if kind == "step":
            return self._goto(st.frame + int(a[0]))
        if kind == "play":
            st.playing = bool(a[0]) if a else not st.playing
            self._next_tick = time.perf_counter()
            return {"gui"}
        if kind == "tick":
            fps = float(self.panels.timeline.fps.value)
            self._next_tick = time.perf_counter() + 1.0 / max(fps, 0.1)
            nxt = st.frame + 1
            if nxt >= len(app.source):
                st.playing = False
                return {"gui"}
            if app.worker.result(st.run, nxt) is None and app.worker_enabled:
                self._want(nxt)
                # pipeline not there yet: its "result" intent ticks again (the timeout is a safety net)
                self._waiting_for = nxt
                self._next_tick = time.perf_counter() + 0.05
                return set()
            self._waiting_for = None
            return self._goto(nxt)
        if kind == "result":
            run, frame = a
            if st.playing and run == st.run and frame == self._waiting_for:
                self._next_tick = time.perf_counter()  # the frame playback waits for: show it now
            if frame == st.frame and (run == st.run or st.view == "compare"):
                return {"result"}
            return {"gui"} if frame % 5 == 0 else set()
        if kind == "labels_changed":
            frame, origin = a
            if frame != st.frame:
                return {"progress"}
            if origin and origin != self.cid:
                self.remote_edit = f"frame {frame} edited by client {origin} at {time.strftime('%H:%M:%S')}"
            return {"labels"}
        if kind == "camera":
            self._set_camera()
            return set()
        if kind == "view":
            st.view = a[0]
            self._want(st.frame)
            self._set_camera()
            return {"frame"}
        if kind == "overlays":
            st.overlays = replace(st.overlays, **{a[0]: bool(a[1])})
            return {"frame"}
        if kind == "run":
            st.run = a[0]
            self._want(st.frame)
            return {"frame"}
        if kind == "tool":
            st.tool = a[0]
            st.drag = None
            return {"labels"}
        if kind == "class":
            st.type_id = int(a[0])
            t = app.schema.by_id(st.type_id)
            self.panels.annotate.cls.value = t.name
            self.panels.annotate.width.value = t.default_width_m
            for name, h in self.panels.annotate.attrs.items():
                spec = t.attribute(name)
                if spec is not None:
                    h.value = str(spec.default)
            return {"labels"}
        if kind == "jump":
            return self._jump(a[0])
        if kind in ("bev_click", "bev_drag", "fish_click", "fish_drag", "edit_cmd"):
            from linemark_studio.editing import handle_edit

            return handle_edit(self, kind, *a)
        if kind == "sequence_opened":
            self.layout = BoardLayout.make(app.source.bev_spec.size_wh, app.source.display_size)
            self.drawer.rebuild()
            self.history = History()
            self.state = replace(ClientState(), view=st.view, overlays=st.overlays)
            self.panels.timeline.slider.max = max(len(app.source) - 1, 1)
            if self.panels.sequences is not None:
                self.panels.sequences.refresh(app)
            self._set_camera()
            return self._goto(0) | {"gui", "progress"}
        if kind == "refresh":
            return set(a[0]) if a else {"frame"}
        raise ValueError(f"unknown intent {kind!r}")

    def _jump(self, how: str) -> set[str]:
        tl = self.panels.timeline
        crit = str(tl.criterion.value)
        m = self.app.metrics(self.state.run)
        scores = frame_scores(crit, m["sigma"], m["gt_error"], m["rejected"])
        j = worst_frame(scores) if how == "worst" else next_flagged_frame(scores, self.state.frame, float(tl.threshold.value))
        if j is None:
            self.notify("Jump", f"no frame {'scored' if how == 'worst' else 'above the threshold'} by {crit} yet "
                                f"({self.app.worker.progress(self.state.run)}/{len(self.app.source)} computed)")
            return set()
        return self._goto(j)

    # ------------------------------------------------------------- camera
    def _set_camera(self) -> None:
        cam = self.client.camera
        fov = float(cam.fov) if cam.fov else 1.3
        aspect = float(cam.aspect) if cam.aspect else 1.4
        self._aspect = aspect
        view = self.state.view
        if view == "3d":
            from linemark_studio.layout import SCENE3D_ORIGIN

            o = np.asarray(SCENE3D_ORIGIN)
            pos = o + np.array([-9.0, 6.0, 9.0])
            with self.client.atomic():
                cam.up_direction = (0.0, 0.0, 1.0)
                cam.position = tuple(pos)
                cam.look_at = tuple(o)
            self.camera_target = (pos, o, time.time())
            return
        b = self.layout.bounds("bev") if view in ("bev",) else self.layout.bounds("board")
        if view == "compare":
            bev = self.layout.bev
            b = (bev.bounds[0], bev.bounds[1] + bev.w + 0.15, bev.bounds[2], bev.bounds[3])
        pos, look, up = top_down_camera(b, fov, aspect)
        with self.client.atomic():
            cam.up_direction = tuple(up)
            cam.position = tuple(pos)
            cam.look_at = tuple(look)
        self.camera_target = (pos, look, time.time())

    # ------------------------------------------------------------- pointer -> pixels
    def board_pixel(self, panel, ray_origin, ray_direction) -> np.ndarray | None:
        hit = ray_hit_z0(ray_origin, ray_direction)
        if hit is None:
            return None
        return panel.world_to_pixel(hit[None, :2])[0]

    def fisheye_panel(self, name: str) -> tuple[CameraName, object] | None:
        for c in CAMERA_ORDER:
            if self.layout.fisheye[c].name == name:
                return c, self.layout.fisheye[c]
        return None

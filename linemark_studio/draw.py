"""Turns (frame, pipeline result, labels, per-client state) into scene and GUI updates of one client.

The board's five images are scene images (so they get click and drag events); overlays and labels
are baked into them, which keeps one node per view and makes every state visible in a screenshot.
All writes of one redraw happen inside ``client.atomic()`` and are flushed together.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from linemark.geometry.rig import CAMERA_ORDER
from linemark.structures import LineDetections, VehicleBoxes
from linemark_studio.layout import SCENE3D_ORIGIN
from linemark_studio.scene3d import Scene3D
from linemark_studio.views_bev import _poly, render_bev
from linemark_studio.views_fisheye import densify, render_fisheye

LABEL_BOX_COLOR = (255, 0, 255)
SELECT_COLOR = (255, 255, 255)
JPEG_Q = 75  # viser's default; decode cost in the browser depends on pixels, hardly on quality
# The board images lie flat on z = 0 with nothing above them: no shadows to cast or receive (with the
# defaults each of them is drawn again into the default light's shadow cascades at every render).
IMAGE_OPTS = dict(format="jpeg", jpeg_quality=JPEG_Q, cast_shadow=False, receive_shadow=False)


def label_boxes_as_vehicles(labels, camera_index: dict[str, int]) -> VehicleBoxes:
    """Annotated boxes -> :class:`VehicleBoxes` (score 1, parked per attribute), for the boundary line."""
    if not labels.boxes:
        return VehicleBoxes.empty()
    return VehicleBoxes(np.array([b.xyxy for b in labels.boxes], np.float32), np.ones(len(labels.boxes), np.float32),
                        np.array([camera_index[b.camera] for b in labels.boxes], np.int8),
                        parked=np.array([bool(b.attributes.get("parked", True)) for b in labels.boxes]))


def boundary_from_labels(labels, rig, spec) -> LineDetections | None:
    """The stationary-vehicle boundary line derived live from the annotated boxes (as the pipeline does)."""
    if not labels.boxes:
        return None
    from linemark.fitting import FittingConfig, to_detections
    from linemark.fitting.boundary import fit_boundary

    cam_index = {c.value: i for i, c in enumerate(CAMERA_ORDER)}
    return to_detections(fit_boundary(label_boxes_as_vehicles(labels, cam_index), rig, spec, FittingConfig()), spec)


def draw_label_lines(img: np.ndarray, labels, schema, state, preview_pts=None) -> None:
    """Annotated polylines (type colour, vertices as dots; selected line white; drawing line dashed)."""
    for ln in labels.lines:
        col = schema.by_id(ln.type_id).color
        pts = np.asarray(ln.points_px, float)
        if state.drag and state.drag.get("line") == ln.id and preview_pts is not None:
            pts = preview_pts
        sel = ln.id == state.sel_line
        _poly(img, pts, SELECT_COLOR if sel else col, 2 if sel else 1, dashed=ln.id == state.drawing)
        for k, p in enumerate(pts):
            r = 4 if (sel and k == state.sel_vertex) else 2
            cv2.circle(img, (int(round(p[0])), int(round(p[1]))), r, SELECT_COLOR if sel else col, -1, cv2.LINE_AA)


def to_scene_image(img: np.ndarray) -> np.ndarray:
    """viser lays scene images out with the image's rows along the node's +y (OpenCV-style, y down);
    the board's +y is up, so rows are flipped once here and every pixel mapping stays row 0 = top."""
    return np.ascontiguousarray(img[::-1])


class BoardDrawer:
    """Owns one client's scene nodes and redraws them."""

    def __init__(self, session):
        self.s = session
        self.handles: dict[str, object] = {}
        self.scene3d: Scene3D | None = None
        self.last_bev: np.ndarray | None = None
        self.last_fisheye: dict = {}
        self.redraw_ms: list[float] = []
        # cumulative CPU seconds of this client's session thread, by part (benchmarks/bench_studio.py):
        # compose = overlays drawn into the images (cache misses only), upload = JPEG encoding and
        # queueing the five images, panels = GUI updates, flush = handing the messages to the websocket
        self.cpu_s: dict[str, float] = {"compose": 0.0, "upload": 0.0, "panels": 0.0, "flush": 0.0}
        self.composed = 0
        self._cache: dict = {}
        self.build()

    # ------------------------------------------------------------- nodes
    def build(self) -> None:
        s, sc = self.s, self.s.client.scene
        lay = s.layout
        app = s.app
        blank = np.zeros((lay.bev.px_h, lay.bev.px_w, 3), np.uint8)
        h = sc.add_image(lay.bev.name, blank, lay.bev.w, lay.bev.h, position=(lay.bev.cx, lay.bev.cy, 0.0), **IMAGE_OPTS)
        self.handles["bev"] = h

        def bev_click(ev, panel=lay.bev):
            uv = s.board_pixel(panel, ev.ray_origin, ev.ray_direction)
            if uv is not None:
                s.post("bev_click", tuple(uv), ev.modifier)

        # viser delivers a click to the callbacks whose modifier filter matches exactly (the default: no
        # modifier held), so shift+click (insert a vertex in the edit tool) needs its own registration
        h.on_click(bev_click)
        h.on_click(modifier="shift")(bev_click)

        @h.on_drag
        def _(ev, panel=lay.bev):
            s.post("bev_drag", ev.phase, tuple(panel.world_to_pixel(np.array([ev.start_position[:2]]))[0]),
                   tuple(panel.world_to_pixel(np.array([ev.end_position[:2]]))[0]), ev.modifier)

        for cam in CAMERA_ORDER:
            p = lay.fisheye[cam]
            blank = np.zeros((p.px_h, p.px_w, 3), np.uint8)
            fh = sc.add_image(p.name, blank, p.w, p.h, position=(p.cx, p.cy, 0.0), **IMAGE_OPTS)
            self.handles[cam.value] = fh
            scale = app.source.display_scale()

            @fh.on_click
            def _(ev, panel=p, cam=cam, scale=scale):
                uv = s.board_pixel(panel, ev.ray_origin, ev.ray_direction)
                if uv is not None:
                    s.post("fish_click", cam.value, tuple(np.asarray(uv) / scale), ev.modifier)

            @fh.on_drag
            def _(ev, panel=p, cam=cam, scale=scale):
                a = panel.world_to_pixel(np.array([ev.start_position[:2]]))[0] / scale
                b = panel.world_to_pixel(np.array([ev.end_position[:2]]))[0] / scale
                s.post("fish_drag", cam.value, ev.phase, tuple(a), tuple(b), ev.modifier)

        b = lay.bev
        self.handles["bev_b"] = sc.add_image("/board/bev_b", np.zeros((b.px_h, b.px_w, 3), np.uint8), b.w, b.h,
                                             position=(b.cx + b.w + 0.15, b.cy, 0.0), visible=False, **IMAGE_OPTS)
        self.handles["label_a"] = sc.add_label("/board/label_a", "A", position=(b.cx - b.w / 2, b.cy + b.h / 2 + 0.1, 0),
                                               visible=False)
        self.handles["label_b"] = sc.add_label("/board/label_b", "B", position=(b.cx + b.w / 2 + 0.15, b.cy + b.h / 2 + 0.1, 0),
                                               visible=False)
        self.scene3d = Scene3D(sc, SCENE3D_ORIGIN, app.source.rig.footprint, app.schema)

    def rebuild(self) -> None:
        for h in self.handles.values():
            try:
                h.remove()
            except Exception:
                pass
        self.handles.clear()
        self.build()

    # ------------------------------------------------------------- redraw
    def redraw(self, dirty: set[str]) -> None:
        t0 = time.perf_counter()
        s = self.s
        cpu = self.cpu_s
        with s.client.atomic():
            if dirty & {"frame", "result", "labels"}:
                self._draw_images(full=bool(dirty & {"frame", "result"}))
            c0 = time.thread_time()
            s.panels.update(dirty)
            c1 = time.thread_time()
            cpu["panels"] += c1 - c0
        s.client.flush()
        cpu["flush"] += time.thread_time() - c1
        self.redraw_ms.append((time.perf_counter() - t0) * 1e3)

    # ------------------------------------------------------------- composing (cached)
    def _key(self, frame: int):
        """Everything a frame's images depend on; equal keys -> identical images."""
        s = self.s
        app, st = s.app, s.state
        other = "B" if st.run == "A" else "A"
        lab = app.store.get(frame)
        on_frame = frame == st.frame
        sel = (st.sel_line, st.sel_vertex, st.sel_box, st.drawing) if on_frame else (None, None, None, None)
        drag = id(st.drag) if (on_frame and st.drag) else None
        res = app.worker.result(st.run, frame)
        res_b = app.worker.result(other, frame) if st.view == "compare" else None
        return (frame, st.view, st.run, st.overlays, id(res), id(res_b), id(lab), sel, drag,
                float(s.panels.annotate.brush_radius.value), id(app.source))

    def compose(self, frame: int) -> dict:
        """The board images of ``frame`` for this client's state: {'bev', 'bev_b'?, <camera>...}."""
        key = self._key(frame)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        c0 = time.thread_time()
        try:
            return self._compose(frame, key)
        finally:
            self.cpu_s["compose"] += time.thread_time() - c0
            self.composed += 1

    def _compose(self, frame: int, key) -> dict:
        s = self.s
        app, st = s.app, s.state
        ov = st.overlays
        fd = app.source.view(frame)
        res = app.worker.result(st.run, frame)
        labels = app.store.get(frame)
        on_frame = frame == st.frame
        drag = st.drag if on_frame else None
        preview = drag.get("preview") if drag else None
        spec = app.source.bev_spec
        boundary = boundary_from_labels(labels, app.source.rig, spec) if ov.boundary else None
        base = res.bev if (res is not None and res.bev is not None) else fd.bev
        err = fd.error or (res.error if res is not None else None)
        bev = render_bev(base, spec, app.schema, ov, masks=_masks(res), gt=fd.gt,
                         raw=res.raw_lines if res is not None else None,
                         filtered=res.filtered_lines if res is not None else None,
                         label_mask=app.store.mask(frame) if ov.labels else None, boundary=boundary, error=err,
                         cars_m=res.cars_m if res is not None else None,
                         keypoints_m=res.keypoints_m if res is not None else None)
        state = st if on_frame else _NoSelection()
        draw_label_lines(bev, labels, app.schema, state, preview_pts=preview if drag and drag.get("line") else None)
        if drag and drag.get("stroke") is not None:
            _poly(bev, np.asarray(drag["stroke"], float), (255, 255, 255),
                  max(1, int(2 * float(s.panels.annotate.brush_radius.value))))
        out = {"bev": bev}
        if st.view == "compare":
            other = "B" if st.run == "A" else "A"
            rb = app.worker.result(other, frame)
            base_b = rb.bev if (rb is not None and rb.bev is not None) else fd.bev
            out["bev_b"] = render_bev(base_b, spec, app.schema, ov, masks=_masks(rb), gt=fd.gt,
                                      raw=rb.raw_lines if rb is not None else None,
                                      filtered=rb.filtered_lines if rb is not None else None,
                                      error=None if rb is not None else f"run {other}: computing...")
        if st.view in ("board", "3d"):
            scale = app.source.display_scale()
            gt_dense = [densify(np.asarray(ln.points_m, float), 0.2) for ln in (getattr(fd.gt, "lines", None) or [])] \
                if ov.gt else []
            flt = res.filtered_lines if (res is not None and ov.filtered) else None
            lines_dense = [densify(flt.extent_m[k], 0.2) for k in range(len(flt))] if flt is not None else None
            for cam in CAMERA_ORDER:
                rc = app.source.rig[cam]
                boxes = res.vehicles.for_camera(cam) if (res is not None and len(res.vehicles)) else None
                gt_boxes = fd.gt.vehicles_2d.for_camera(cam) if (fd.gt is not None and ov.gt) else None
                img = render_fisheye(fd.display[cam], rc, scale, app.schema, boxes=boxes if ov.boxes else None,
                                     gt_boxes=gt_boxes,
                                     lines=flt, gt_dense=gt_dense, lines_dense=lines_dense, show_gt=ov.gt)
                for b in labels.boxes:
                    if b.camera != cam.value:
                        continue
                    xyxy = b.xyxy
                    if drag and drag.get("box") == b.id and preview is not None:
                        xyxy = preview
                    x0, y0, x1, y1 = (np.asarray(xyxy) * scale).round().astype(int)
                    cv2.rectangle(img, (x0, y0), (x1, y1), SELECT_COLOR if b.id == state.sel_box else LABEL_BOX_COLOR, 2)
                if drag and drag.get("new_box") == cam.value and preview is not None:
                    x0, y0, x1, y1 = (np.asarray(preview) * scale).round().astype(int)
                    cv2.rectangle(img, (x0, y0), (x1, y1), SELECT_COLOR, 1)
                out[cam.value] = img
        # the entry keeps the objects whose id() is in its key alive, so ids are never reused meanwhile
        out["_keep"] = (res, app.worker.result("B" if st.run == "A" else "A", frame), labels, drag)
        self._cache[key] = out
        while len(self._cache) > 6:
            self._cache.pop(next(iter(self._cache)))
        return out

    def prefetch(self) -> bool:
        """Compose the next frame ahead of a step (idle time only); True if it did work."""
        st = self.s.state
        nxt = st.frame + 1
        if nxt >= len(self.s.app.source) or self.s.app.worker.result(st.run, nxt) is None:
            return False
        if self._key(nxt) in self._cache:
            return False
        self.compose(nxt)
        return True

    def _draw_images(self, full: bool) -> None:
        imgs = self.compose(self.s.state.frame)
        c0 = time.thread_time()
        try:
            self._upload(imgs, full)
        finally:
            self.cpu_s["upload"] += time.thread_time() - c0

    def _upload(self, imgs: dict, full: bool) -> None:
        s = self.s
        app, st = s.app, s.state
        self.handles["bev"].image = to_scene_image(imgs["bev"])
        self.last_bev = imgs["bev"]
        if "bev_b" in imgs:
            other = "B" if st.run == "A" else "A"
            self.handles["bev_b"].image = to_scene_image(imgs["bev_b"])
            self.handles["label_a"].text = f"{st.run}: {app.worker.params(st.run).label()}"
            self.handles["label_b"].text = f"{other}: {app.worker.params(other).label()}"
        for k in ("bev_b", "label_a", "label_b"):
            self.handles[k].visible = st.view == "compare"
        for cam in CAMERA_ORDER:
            self.handles[cam.value].visible = st.view in ("board", "3d")
            if cam.value in imgs:
                self.handles[cam.value].image = to_scene_image(imgs[cam.value])
                self.last_fisheye[cam.value] = imgs[cam.value]
        if self.scene3d is not None:  # the 3D scene is drawn (and rendered by the browser) in its view only
            self.scene3d.frame.visible = st.view == "3d"
        if full and self.scene3d is not None and st.view == "3d":
            res = s.result()
            self.scene3d.update(res.filtered_lines if res is not None else None, app.source.view(st.frame).gt,
                                st.overlays.gt, cars_m=res.cars_m if (res is not None and st.overlays.boxes) else None)


class _NoSelection:
    """Selection state of a frame the client is not on (prefetched): nothing selected or drawn."""

    sel_line = sel_vertex = sel_box = drawing = drag = None


def _masks(res):
    if res is None or res.mask_labels is None:
        return None
    from linemark.structures import BevMasks

    return _LabelsOnly(res.mask_labels) if not isinstance(res.mask_labels, BevMasks) else res.mask_labels


class _LabelsOnly:
    """Duck-typed BevMasks for drawing (labels only; probabilities are not cached)."""

    def __init__(self, labels):
        self.labels = labels

"""Pointer and command intents -> label edits through the shared store (with undo records).

Runs on the session thread only. Every committed edit is one ``store.apply`` (atomic autosave,
conflict checks) plus one undo record; drags show a preview and commit once, at ``end``.
"""

from __future__ import annotations

import numpy as np

from linemark_studio import labels as L
from linemark_studio.annotate import box_hit, drag_box, nearest_line, nearest_vertex

MIN_BOX_PX = 4.0


def commit(session, what: str, edit) -> L.FrameLabels:
    """Apply ``edit`` to the session's frame, record undo, return the new labels."""
    store = session.app.store
    frame = session.state.frame
    before = store.get(frame)
    after = store.apply(frame, edit, origin=session.cid)
    session.history.record(frame, before, after, what)
    return after


def _attrs(session) -> dict:
    t = session.app.schema.by_id(session.state.type_id)
    out = {}
    for name, h in session.panels.annotate.attrs.items():
        spec = t.attribute(name)
        if spec is None:
            continue
        val = next((v for v in spec.values if str(v) == str(h.value)), spec.default)
        out[name] = val
    return out


def handle_edit(session, kind: str, *a) -> set[str]:
    st = session.state
    store = session.app.store
    labels = store.get(st.frame)
    if kind == "bev_click":
        uv, mod = a
        if not session.layout.bev.contains_pixel(uv):
            return set()
        if st.tool == "line":
            if st.drawing is None or st.drawing not in {ln.id for ln in labels.lines}:
                width = float(session.panels.annotate.width.value)
                holder = {}

                def add(x):
                    out, lid = L.add_line(x, st.type_id, [uv], width, _attrs(session))
                    holder["id"] = lid
                    return out

                commit(session, "add line", add)
                st.drawing = st.sel_line = holder["id"]
            else:
                ln = labels.line(st.drawing)
                commit(session, "add vertex", lambda x: L.append_vertex(x, ln.id, uv, base_rev=ln.rev))
            return {"labels"}
        if st.tool == "edit":
            if mod == "shift" and st.sel_line:
                ln = labels.line(st.sel_line)
                k = L.nearest_segment_insert_index(ln.points_px, uv)
                commit(session, "insert vertex", lambda x: L.insert_vertex(x, ln.id, k, uv, base_rev=ln.rev))
                st.sel_vertex = k
                return {"labels"}
            hit = nearest_vertex(labels.lines, uv)
            if hit:
                st.sel_line, st.sel_vertex = hit
            else:
                st.sel_line, st.sel_vertex = nearest_line(labels.lines, uv), None
            st.sel_box = None
            return {"labels"}
        if st.tool in ("brush", "eraser"):
            _stroke(session, [uv])
            return {"labels"}
        return set()
    if kind == "bev_drag":
        phase, start, end, _mod = a
        if st.tool in ("brush", "eraser"):
            if phase == "start" or st.drag is None:
                st.drag = {"stroke": [start]}
            st.drag["stroke"].append(end)
            if phase == "end":
                pts = st.drag["stroke"]
                st.drag = None
                _stroke(session, pts)
            return {"labels"}
        if st.tool == "edit":
            if phase == "start":
                hit = nearest_vertex(labels.lines, start)
                if not hit:
                    st.drag = None
                    return set()
                st.sel_line, st.sel_vertex = hit
                ln = labels.line(hit[0])
                st.drag = {"line": ln.id, "vertex": hit[1], "rev": ln.rev, "preview": np.asarray(ln.points_px, float)}
            if st.drag is None or "line" not in st.drag:
                return set()
            pts = np.asarray(labels.line(st.drag["line"]).points_px, float)
            pts[st.drag["vertex"]] = end
            st.drag["preview"] = pts
            if phase == "end":
                d = st.drag
                st.drag = None
                commit(session, "move vertex", lambda x: L.move_vertex(x, d["line"], d["vertex"], end, base_rev=d["rev"]))
            return {"labels"}
        return set()
    if kind == "fish_click":
        cam, xy, _mod = a
        hit = box_hit(labels.boxes, cam, xy)
        st.sel_box = hit[0] if hit else None
        if hit:
            st.sel_line = st.sel_vertex = None
        return {"labels"}
    if kind == "fish_drag":
        cam, phase, start, end, _mod = a
        if st.tool == "box":
            if phase == "start" or st.drag is None:
                st.drag = {"new_box": cam, "start": start}
            x0, y0 = st.drag["start"]
            st.drag["preview"] = (min(x0, end[0]), min(y0, end[1]), max(x0, end[0]), max(y0, end[1]))
            if phase == "end":
                box = st.drag["preview"]
                st.drag = None
                if box[2] - box[0] >= MIN_BOX_PX and box[3] - box[1] >= MIN_BOX_PX:
                    holder = {}
                    attrs = session.app.schema.vehicle.default_attributes()

                    def add(x):
                        out, bid = L.add_box(x, cam, _clip_box(session, box), attrs)
                        holder["id"] = bid
                        return out

                    commit(session, "add box", add)
                    st.sel_box = holder["id"]
            return {"labels"}
        if st.tool == "edit":
            if phase == "start":
                hit = box_hit(labels.boxes, cam, start)
                if not hit:
                    st.drag = None
                    return set()
                b = labels.box(hit[0])
                st.sel_box = b.id
                st.drag = {"box": b.id, "part": hit[1], "start": start, "rev": b.rev, "xyxy": b.xyxy, "preview": b.xyxy}
            if st.drag is None or "box" not in st.drag:
                return set()
            d = st.drag
            d["preview"] = drag_box(d["xyxy"], d["part"], d["start"], end)
            if phase == "end":
                st.drag = None
                box = _clip_box(session, d["preview"])
                commit(session, "move box", lambda x: L.set_box(x, d["box"], box, base_rev=d["rev"]))
            return {"labels"}
        return set()
    if kind == "edit_cmd":
        return _command(session, a[0], *a[1:])
    return set()


def _clip_box(session, box):
    w, h = session.app.source.image_size
    x0, y0, x1, y1 = box
    return (float(np.clip(x0, 0, w)), float(np.clip(y0, 0, h)), float(np.clip(x1, 0, w)), float(np.clip(y1, 0, h)))


def _stroke(session, pts) -> None:
    st = session.state
    t = session.app.schema.by_id(st.type_id)
    if st.tool == "eraser":
        cls = 0
    elif t.mask_class is None:
        session.notify("Brush", f"'{t.name}' has no mask class; pick a painted type (1-3)", "yellow")
        return
    else:
        cls = t.mask_class
    r = float(session.panels.annotate.brush_radius.value)
    commit(session, "eraser" if cls == 0 else "brush", lambda x: L.add_stroke(x, cls, r, pts))


def _command(session, cmd: str, *args) -> set[str]:
    st = session.state
    app = session.app
    store = app.store
    labels = store.get(st.frame)
    if cmd == "finish":
        st.drawing = None
        return {"labels"}
    if cmd == "delete":
        if st.sel_box:
            bid = st.sel_box
            rev = labels.box(bid).rev
            commit(session, "delete box", lambda x: L.delete_box(x, bid, base_rev=rev))
            st.sel_box = None
        elif st.sel_line:
            lid, k = st.sel_line, st.sel_vertex
            rev = labels.line(lid).rev
            if k is not None:
                commit(session, "delete vertex", lambda x: L.delete_vertex(x, lid, k, base_rev=rev))
                st.sel_vertex = None
            else:
                commit(session, "delete line", lambda x: L.delete_line(x, lid, base_rev=rev))
                st.sel_line = None
            if st.drawing == lid and lid not in {ln.id for ln in store.get(st.frame).lines}:
                st.drawing = None
        return {"labels"}
    if cmd == "undo":
        e = session.history.undo(store, origin=session.cid)
        if e is None:
            session.notify("Undo", "nothing to undo")
        elif e.frame != st.frame:
            session._goto(e.frame)
        st.drawing = None
        return {"labels", "frame"}
    if cmd == "redo":
        e = session.history.redo(store, origin=session.cid)
        if e is None:
            session.notify("Redo", "nothing to redo")
        elif e.frame != st.frame:
            session._goto(e.frame)
        return {"labels", "frame"}
    if cmd == "copy_prev":
        if st.frame == 0:
            session.notify("Copy", "frame 0 has no previous frame")
            return set()
        src = store.get(st.frame - 1)
        if src.is_empty:  # copying nothing would only wipe this frame's labels
            session.notify("Copy", f"frame {st.frame - 1} has no labels: nothing copied", "yellow")
            return set()
        commit(session, "copy previous", lambda x: L.copy_content(x, src))
        return {"labels"}
    if cmd == "preannotate":
        res = app.worker.result(st.run, st.frame)
        if res is None:
            session.notify("Pre-annotate", "the pipeline has not reached this frame yet", "yellow")
            return set()
        from linemark_studio.preannotate import labels_from_result

        commit(session, "pre-annotate", lambda x: labels_from_result(x, res, app.source, app.schema))
        return {"labels"}
    if cmd == "review":
        state, note = args
        commit(session, "review", lambda x: L.set_review(x, state, note, app.schema))
        return {"labels", "progress"}
    raise ValueError(f"unknown command {cmd!r}")

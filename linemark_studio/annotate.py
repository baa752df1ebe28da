"""The Annotate panel and the pointer-tool logic (pure hit tests: which vertex, line or box a pixel hits).

Tools (BEV unless noted):
  * **line**: each click appends a vertex to the line being drawn (the first click starts it, in
    the active class with its default width and attributes); *Finish line* (Enter) ends it;
  * **edit**: click selects the nearest vertex/line; drag a vertex to move it; shift+click inserts
    a vertex on the selected line; Delete removes the selected vertex (or the line/box);
    on a fisheye view: drag inside a box moves it, drag a corner resizes it;
  * **brush** / **eraser**: drag paints the active class into (or erases from) the label mask;
  * **box** (fisheye views): drag a rectangle to add a vehicle box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from annotations import LabelSchema

TOOLS = ("line", "edit", "brush", "eraser", "box")
PICK_RADIUS_PX = 10.0


def nearest_vertex(lines, uv, radius: float = PICK_RADIUS_PX) -> tuple[str, int] | None:
    """(line id, vertex index) of the vertex nearest ``uv`` within ``radius`` px, else None."""
    best, best_d = None, radius
    q = np.asarray(uv, float)
    for ln in lines:
        if not ln.points_px:
            continue
        d = np.linalg.norm(np.asarray(ln.points_px, float) - q, axis=1)
        k = int(np.argmin(d))
        if d[k] <= best_d:
            best, best_d = (ln.id, k), float(d[k])
    return best


def point_segment_distance(p, a, b) -> float:
    p, a, b = (np.asarray(x, float) for x in (p, a, b))
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + t * ab - p))


def nearest_line(lines, uv, radius: float = PICK_RADIUS_PX) -> str | None:
    best, best_d = None, radius
    for ln in lines:
        pts = ln.points_px
        ds = [point_segment_distance(uv, a, b) for a, b in zip(pts[:-1], pts[1:], strict=True)] or \
             ([float(np.linalg.norm(np.subtract(uv, pts[0])))] if pts else [])
        if ds and min(ds) <= best_d:
            best, best_d = ln.id, min(ds)
    return best


def box_hit(boxes, camera: str, xy, corner_frac: float = 0.2, min_corner_px: float = 8.0
            ) -> tuple[str, str] | None:
    """(box id, part) hit by full-image pixel ``xy`` on ``camera``: part is 'inside' or a corner
    'x0y0' / 'x1y0' / 'x0y1' / 'x1y1'. The innermost (smallest) box wins."""
    x, y = float(xy[0]), float(xy[1])
    hits = []
    for b in boxes:
        if b.camera != camera:
            continue
        x0, y0, x1, y1 = b.xyxy
        rx = max(min_corner_px, corner_frac * (x1 - x0))
        ry = max(min_corner_px, corner_frac * (y1 - y0))
        if not (x0 - rx / 2 <= x <= x1 + rx / 2 and y0 - ry / 2 <= y <= y1 + ry / 2):
            continue
        part = "inside"
        for cx, nx in ((x0, "x0"), (x1, "x1")):
            for cy, ny in ((y0, "y0"), (y1, "y1")):
                if abs(x - cx) <= rx and abs(y - cy) <= ry:
                    part = nx + ny
        if part == "inside" and not (x0 <= x <= x1 and y0 <= y <= y1):
            continue
        hits.append(((x1 - x0) * (y1 - y0), b.id, part))
    if not hits:
        return None
    _, bid, part = min(hits)
    return bid, part


def drag_box(xyxy, part: str, start, end) -> tuple[float, float, float, float]:
    """The box after dragging ``part`` ('inside' moves, a corner resizes) from ``start`` to ``end``."""
    x0, y0, x1, y1 = (float(c) for c in xyxy)
    dx, dy = float(end[0]) - float(start[0]), float(end[1]) - float(start[1])
    if part == "inside":
        return (x0 + dx, y0 + dy, x1 + dx, y1 + dy)
    if "x0" in part:
        x0 += dx
    if "x1" in part:
        x1 += dx
    if "y0" in part:
        y0 += dy
    if "y1" in part:
        y1 += dy
    return (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))


@dataclass
class AnnotatePanel:
    tool: object
    cls: object
    width: object
    attrs: dict
    finish: object
    delete: object
    undo_redo: object
    copy_prev: object
    preannotate: object
    brush_radius: object
    review: object
    note: object
    set_review: object
    progress: object
    status: object
    export: object
    import_btn: object
    export_dir: object


def make_annotate_panel(gui, schema: LabelSchema) -> AnnotatePanel:
    tool = gui.add_dropdown("Tool", TOOLS, initial_value="line",
                            hint="line: click to add vertices · edit: select/move/insert · brush/eraser: drag · box: drag on a fisheye view")
    cls = gui.add_dropdown("Class (1-4)", [t.name for t in schema.line_types], initial_value=schema.line_types[0].name)
    width = gui.add_number("Width (m)", initial_value=schema.line_types[0].default_width_m, min=0.01, max=2.0, step=0.01)
    attrs = {}
    names = sorted({a.name for t in schema.line_types for a in t.attributes})
    for name in names:
        vals = []
        for t in schema.line_types:
            a = t.attribute(name)
            if a is not None:
                vals.extend(str(v) for v in a.values if str(v) not in vals)
        first = schema.line_types[0].attribute(name)
        attrs[name] = gui.add_dropdown(name.capitalize(), vals, initial_value=str(first.default) if first else vals[0])
    finish = gui.add_button("Finish line (Enter)")
    delete = gui.add_button("Delete selected (Del)", color="red")
    undo_redo = gui.add_button_group("History", options=("Undo", "Redo"))
    copy_prev = gui.add_button("Copy labels from previous frame")
    preannotate = gui.add_button("Pre-annotate from pipeline")
    brush_radius = gui.add_slider("Brush radius (px)", min=1, max=30, step=1, initial_value=4)
    with gui.add_folder("Review"):
        review = gui.add_dropdown("State", list(schema.review_states), initial_value=schema.review_states[0])
        note = gui.add_text("Note", "")
        set_review = gui.add_button("Set review state")
    progress = gui.add_markdown("")
    status = gui.add_markdown("")
    with gui.add_folder("Export / import", expand_by_default=False):
        export_dir = gui.add_text("Folder", "exports")
        export = gui.add_button("Export masks + COCO + polylines")
        import_btn = gui.add_button("Import polylines + COCO")
    return AnnotatePanel(tool, cls, width, attrs, finish, delete, undo_redo, copy_prev, preannotate, brush_radius,
                         review, note, set_review, progress, status, export, import_btn, export_dir)

"""The label model of one frame: line polylines in the BEV, vehicle boxes on the fisheye views, mask
touch-up strokes and the review state — plus the pure edit functions and the mask rasteriser.

Values are frozen; every edit returns a new :class:`FrameLabels` (so undo is a snapshot and two
clients can never mutate each other's copy). Each line and box carries its own ``rev`` so an edit on
an object another client has changed meanwhile is detected (see ``labels_store``).

Coordinates: line points are BEV pixels (u, v) as float; boxes are XYXY fisheye-image pixels.
The pixel-wise BEV label mask (paper Fig. 9) is *derived*: the polylines of the painted types drawn
at their width (``width_m / m_per_px`` pixels), then the brush/eraser strokes applied in order.
The on-disk format is documented in ``docs/annotation_format.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from annotations import LabelSchema
from linemark.errors import LineMarkError
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CameraName

LABELS_FORMAT = "linemark.labels"
LABELS_VERSION = 1


class LabelError(LineMarkError):
    """A label file or edit is invalid (bad JSON, unknown type, bad coordinates)."""


class ConflictError(LineMarkError):
    """An edit is based on a revision that another client or process has since changed."""


@dataclass(frozen=True)
class LineLabel:
    """A polyline label. ``points_px``: tuple of (u, v) BEV pixels (>= 1 point while drawing)."""

    id: str
    type_id: int
    points_px: tuple[tuple[float, float], ...]
    width_m: float
    attributes: dict[str, Any] = field(default_factory=dict)
    rev: int = 0


@dataclass(frozen=True)
class BoxLabel:
    """A vehicle box on one fisheye view: ``xyxy`` image pixels (x0 < x1, y0 < y1)."""

    id: str
    camera: str
    xyxy: tuple[float, float, float, float]
    attributes: dict[str, Any] = field(default_factory=dict)
    rev: int = 0


@dataclass(frozen=True)
class MaskStroke:
    """A brush (paint ``class_id``) or eraser (``class_id`` 0) stroke of ``radius_px`` along ``points_px``."""

    class_id: int
    radius_px: float
    points_px: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class FrameLabels:
    """Everything labelled on one frame. ``revision`` counts the saves of this frame's file."""

    frame: int
    lines: tuple[LineLabel, ...] = ()
    boxes: tuple[BoxLabel, ...] = ()
    strokes: tuple[MaskStroke, ...] = ()
    review: str = "unlabelled"
    note: str = ""
    revision: int = 0
    next_id: int = 1

    @property
    def is_empty(self) -> bool:
        return not (self.lines or self.boxes or self.strokes)

    def line(self, line_id: str) -> LineLabel:
        for ln in self.lines:
            if ln.id == line_id:
                return ln
        raise ConflictError(f"frame {self.frame}: line '{line_id}' no longer exists (deleted by another edit)")

    def box(self, box_id: str) -> BoxLabel:
        for b in self.boxes:
            if b.id == box_id:
                return b
        raise ConflictError(f"frame {self.frame}: box '{box_id}' no longer exists (deleted by another edit)")


# ------------------------------------------------------------------ pure edits (return new labels)
def _new_id(labels: FrameLabels, prefix: str) -> tuple[str, FrameLabels]:
    return f"{prefix}{labels.next_id}", replace(labels, next_id=labels.next_id + 1)


def _check_rev(obj: LineLabel | BoxLabel, base_rev: int | None, frame: int) -> None:
    if base_rev is not None and obj.rev != base_rev:
        kind = "line" if isinstance(obj, LineLabel) else "box"
        raise ConflictError(f"frame {frame}: {kind} '{obj.id}' was changed by another client "
                            f"(now rev {obj.rev}, you edited rev {base_rev}); your edit was not applied")


def add_line(labels: FrameLabels, type_id: int, points_px, width_m: float, attributes: dict | None = None
             ) -> tuple[FrameLabels, str]:
    lid, labels = _new_id(labels, "l")
    pts = tuple((float(u), float(v)) for u, v in points_px)
    ln = LineLabel(lid, int(type_id), pts, float(width_m), dict(attributes or {}), rev=1)
    return replace(labels, lines=labels.lines + (ln,)), lid


def _replace_line(labels: FrameLabels, line_id: str, base_rev: int | None, **changes) -> FrameLabels:
    old = labels.line(line_id)
    _check_rev(old, base_rev, labels.frame)
    new = replace(old, rev=old.rev + 1, **changes)
    return replace(labels, lines=tuple(new if ln.id == line_id else ln for ln in labels.lines))


def append_vertex(labels: FrameLabels, line_id: str, uv, base_rev: int | None = None) -> FrameLabels:
    old = labels.line(line_id)
    return _replace_line(labels, line_id, base_rev, points_px=old.points_px + ((float(uv[0]), float(uv[1])),))


def move_vertex(labels: FrameLabels, line_id: str, index: int, uv, base_rev: int | None = None) -> FrameLabels:
    old = labels.line(line_id)
    if not 0 <= index < len(old.points_px):
        raise LabelError(f"frame {labels.frame}: line '{line_id}' has no vertex {index}")
    pts = list(old.points_px)
    pts[index] = (float(uv[0]), float(uv[1]))
    return _replace_line(labels, line_id, base_rev, points_px=tuple(pts))


def insert_vertex(labels: FrameLabels, line_id: str, index: int, uv, base_rev: int | None = None) -> FrameLabels:
    """Insert a vertex before position ``index`` (``index == len`` appends)."""
    old = labels.line(line_id)
    if not 0 <= index <= len(old.points_px):
        raise LabelError(f"frame {labels.frame}: line '{line_id}' cannot insert at {index}")
    pts = list(old.points_px)
    pts.insert(index, (float(uv[0]), float(uv[1])))
    return _replace_line(labels, line_id, base_rev, points_px=tuple(pts))


def delete_vertex(labels: FrameLabels, line_id: str, index: int, base_rev: int | None = None) -> FrameLabels:
    old = labels.line(line_id)
    if not 0 <= index < len(old.points_px):
        raise LabelError(f"frame {labels.frame}: line '{line_id}' has no vertex {index}")
    pts = old.points_px[:index] + old.points_px[index + 1:]
    if not pts:
        return delete_line(labels, line_id, base_rev)
    return _replace_line(labels, line_id, base_rev, points_px=pts)


def nearest_segment_insert_index(points_px, uv) -> int:
    """Where a new vertex at ``uv`` belongs: after the end of the nearest segment's first vertex."""
    p = np.asarray(points_px, float)
    q = np.asarray(uv, float)
    if len(p) < 2:
        return len(p)
    a, b = p[:-1], p[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-9), 0, 1)
    d = np.linalg.norm(a + t[:, None] * ab - q, axis=1)
    return int(np.argmin(d)) + 1


def set_line_props(labels: FrameLabels, line_id: str, base_rev: int | None = None, **changes) -> FrameLabels:
    """Change ``type_id``, ``width_m`` or ``attributes`` of a line."""
    allowed = {"type_id", "width_m", "attributes"}
    bad = set(changes) - allowed
    if bad:
        raise LabelError(f"frame {labels.frame}: line fields {sorted(bad)} cannot be set")
    return _replace_line(labels, line_id, base_rev, **changes)


def delete_line(labels: FrameLabels, line_id: str, base_rev: int | None = None) -> FrameLabels:
    _check_rev(labels.line(line_id), base_rev, labels.frame)
    return replace(labels, lines=tuple(ln for ln in labels.lines if ln.id != line_id))


def _norm_box(xyxy) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = (float(c) for c in xyxy)
    return (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))


def add_box(labels: FrameLabels, camera: str, xyxy, attributes: dict | None = None) -> tuple[FrameLabels, str]:
    CameraName(camera)
    bid, labels = _new_id(labels, "b")
    b = BoxLabel(bid, str(camera), _norm_box(xyxy), dict(attributes or {}), rev=1)
    return replace(labels, boxes=labels.boxes + (b,)), bid


def set_box(labels: FrameLabels, box_id: str, xyxy, base_rev: int | None = None) -> FrameLabels:
    old = labels.box(box_id)
    _check_rev(old, base_rev, labels.frame)
    new = replace(old, xyxy=_norm_box(xyxy), rev=old.rev + 1)
    return replace(labels, boxes=tuple(new if b.id == box_id else b for b in labels.boxes))


def delete_box(labels: FrameLabels, box_id: str, base_rev: int | None = None) -> FrameLabels:
    _check_rev(labels.box(box_id), base_rev, labels.frame)
    return replace(labels, boxes=tuple(b for b in labels.boxes if b.id != box_id))


def add_stroke(labels: FrameLabels, class_id: int, radius_px: float, points_px) -> FrameLabels:
    s = MaskStroke(int(class_id), float(radius_px), tuple((float(u), float(v)) for u, v in points_px))
    return replace(labels, strokes=labels.strokes + (s,))


def set_review(labels: FrameLabels, state: str, note: str, schema: LabelSchema) -> FrameLabels:
    if state not in schema.review_states:
        raise LabelError(f"frame {labels.frame}: review state '{state}' is not one of {list(schema.review_states)}")
    return replace(labels, review=state, note=str(note))


def copy_content(dst: FrameLabels, src: FrameLabels) -> FrameLabels:
    """``dst`` with the lines, boxes and strokes of ``src`` (fresh ids; review state kept)."""
    out = replace(dst, lines=(), boxes=(), strokes=src.strokes)
    for ln in src.lines:
        out, _ = add_line(out, ln.type_id, ln.points_px, ln.width_m, ln.attributes)
    for b in src.boxes:
        out, _ = add_box(out, b.camera, b.xyxy, b.attributes)
    return out


# ------------------------------------------------------------------ rasterisation
def rasterise_mask(labels: FrameLabels, spec: BevSpec, schema: LabelSchema) -> np.ndarray:
    """(H, W) uint8 mask class ids at ``spec``: painted-type polylines at their width, then strokes."""
    mask = np.zeros(spec.shape, np.uint8)
    shift = 4  # sub-pixel precision for cv2 drawing
    scale = 1 << shift
    for ln in labels.lines:
        mc = schema.by_id(ln.type_id).mask_class
        if mc is None or not ln.points_px:
            continue
        thick = max(1, int(round(ln.width_m / spec.m_per_px)))
        pts = np.round(np.asarray(ln.points_px, np.float64) * scale).astype(np.int32).reshape(-1, 1, 2)
        if len(pts) == 1:
            cv2.circle(mask, tuple(pts[0, 0]), max(1, thick // 2) * scale, int(mc), -1, cv2.LINE_8, shift)
        else:
            cv2.polylines(mask, [pts], False, int(mc), thick, cv2.LINE_8, shift)
    for s in labels.strokes:
        pts = np.round(np.asarray(s.points_px, np.float64) * scale).astype(np.int32).reshape(-1, 1, 2)
        r = max(1, int(round(s.radius_px)))
        for p in pts[:, 0]:
            cv2.circle(mask, (int(p[0]), int(p[1])), r * scale, int(s.class_id), -1, cv2.LINE_8, shift)
        if len(pts) > 1:
            cv2.polylines(mask, [pts], False, int(s.class_id), 2 * r, cv2.LINE_8, shift)
    return mask


# ------------------------------------------------------------------ JSON (de)serialisation
def labels_to_dict(labels: FrameLabels, sequence: str, spec: BevSpec, mask_file: str) -> dict[str, Any]:
    return {
        "format": LABELS_FORMAT, "version": LABELS_VERSION, "sequence": sequence, "frame": labels.frame,
        "revision": labels.revision, "next_id": labels.next_id,
        "bev": {"height_px": spec.height_px, "width_px": spec.width_px, "m_per_px": spec.m_per_px,
                "ego_u": spec.ego_u, "ego_v": spec.ego_v},
        "lines": [{"id": ln.id, "type_id": ln.type_id, "points_px": [list(p) for p in ln.points_px],
                   "width_m": ln.width_m, "attributes": ln.attributes, "rev": ln.rev} for ln in labels.lines],
        "boxes": [{"id": b.id, "camera": b.camera, "xyxy": list(b.xyxy), "attributes": b.attributes, "rev": b.rev}
                  for b in labels.boxes],
        "strokes": [{"class_id": s.class_id, "radius_px": s.radius_px, "points_px": [list(p) for p in s.points_px]}
                    for s in labels.strokes],
        "review": {"state": labels.review, "note": labels.note},
        "mask_file": mask_file,
    }


def _points(v: Any, where: str) -> tuple[tuple[float, float], ...]:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1, 2)
    except (TypeError, ValueError):
        raise LabelError(f"{where} must be a list of [u, v] pairs") from None
    if not np.all(np.isfinite(a)):
        raise LabelError(f"{where} contains NaN or inf")
    return tuple((float(u), float(w)) for u, w in a)


def labels_from_dict(d: Any, schema: LabelSchema, source: str) -> FrameLabels:
    """Parse and validate a label file's dict; raises :class:`LabelError` naming ``source`` and the field."""
    if not isinstance(d, dict) or d.get("format") != LABELS_FORMAT:
        raise LabelError(f"{source}: field 'format' must be '{LABELS_FORMAT}'")
    if d.get("version") != LABELS_VERSION:
        raise LabelError(f"{source}: field 'version' is {d.get('version')!r}, this studio reads {LABELS_VERSION}")
    try:
        frame = int(d["frame"])
        revision = int(d.get("revision", 0))
    except (KeyError, TypeError, ValueError):
        raise LabelError(f"{source}: field 'frame'/'revision' must be integers") from None
    lines = []
    for i, ln in enumerate(d.get("lines", [])):
        where = f"{source}: field 'lines[{i}]"
        try:
            tid = int(ln["type_id"])
            schema.by_id(tid)
            lines.append(LineLabel(str(ln["id"]), tid, _points(ln["points_px"], where + ".points_px'"),
                                   float(ln.get("width_m", schema.by_id(tid).default_width_m)),
                                   schema.validate_attributes(tid, ln.get("attributes", {}), source, fill_defaults=False),
                                   int(ln.get("rev", 1))))
        except LabelError:
            raise
        except LineMarkError as exc:
            raise LabelError(f"{where}': {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise LabelError(f"{where}' is malformed ({exc})") from None
    boxes = []
    for i, b in enumerate(d.get("boxes", [])):
        where = f"{source}: field 'boxes[{i}]"
        try:
            cam = CameraName(b["camera"]).value
            xyxy = _points(b["xyxy"], where + ".xyxy'")
            if len(xyxy) != 2:
                raise LabelError(f"{where}.xyxy' must have 4 numbers")
            boxes.append(BoxLabel(str(b["id"]), cam, _norm_box(xyxy[0] + xyxy[1]), dict(b.get("attributes", {})),
                                  int(b.get("rev", 1))))
        except LabelError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise LabelError(f"{where}' is malformed ({exc})") from None
    strokes = []
    for i, s in enumerate(d.get("strokes", [])):
        where = f"{source}: field 'strokes[{i}]"
        try:
            strokes.append(MaskStroke(int(s["class_id"]), float(s["radius_px"]), _points(s["points_px"], where + "'")))
        except (KeyError, TypeError, ValueError) as exc:
            raise LabelError(f"{where}' is malformed ({exc})") from None
    review = d.get("review", {}) or {}
    state = review.get("state", "unlabelled")
    if state not in schema.review_states:
        raise LabelError(f"{source}: field 'review.state' = {state!r} is not one of {list(schema.review_states)}")
    ids = [x.id for x in lines] + [x.id for x in boxes]
    if len(set(ids)) != len(ids):
        raise LabelError(f"{source}: field 'lines'/'boxes' has duplicate ids")
    next_id = int(d.get("next_id", len(ids) + 1))
    for x in ids:
        if x[1:].isdigit():
            next_id = max(next_id, int(x[1:]) + 1)
    return FrameLabels(frame=frame, lines=tuple(lines), boxes=tuple(boxes), strokes=tuple(strokes),
                       review=state, note=str(review.get("note", "")), revision=revision, next_id=next_id)

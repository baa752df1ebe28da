"""Exports and imports of a sequence's labels (format in ``docs/annotation_format.md``).

* ``masks/<frame:06d>.png``: the pixel-wise BEV label mask (uint8 mask class ids) of every labelled frame;
* ``vehicles_coco.json``: the vehicle boxes as COCO (one image per frame and camera, bbox = x, y, w, h);
* ``lines_polylines.json``: the line polylines (BEV pixels and ego metres, width, attributes), the
  mask touch-up strokes and the review states.

Importing the COCO and polylines files back reproduces the same labels (ids, geometry, attributes,
strokes, review), hence the same masks. Import never overwrites silently: it goes through the
store like any edit (atomic, conflict-checked) and only touches frames present in the files.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2

from linemark.fileio import atomic_write_bytes, atomic_write_text
from linemark.geometry.rig import CAMERA_ORDER
from linemark_studio import labels as L
from linemark_studio.labels_store import LabelStore

POLY_FORMAT = "linemark.polylines"
COCO_FILE = "vehicles_coco.json"
POLY_FILE = "lines_polylines.json"


def coco_image_id(frame: int, camera: str) -> int:
    return frame * 10 + [c.value for c in CAMERA_ORDER].index(camera) + 1


def export_coco(store: LabelStore, image_size: tuple[int, int], frames: list[int]) -> dict:
    w, h = image_size
    veh = store.schema.vehicle
    images, anns = [], []
    for f in frames:
        lab = store.get(f)
        for cam in CAMERA_ORDER:
            images.append({"id": coco_image_id(f, cam.value), "file_name": f"images/{cam.value}/{f:06d}.jpg",
                           "width": w, "height": h, "frame": f, "camera": cam.value})
        for b in lab.boxes:
            x0, y0, x1, y1 = b.xyxy
            anns.append({"id": len(anns) + 1, "image_id": coco_image_id(f, b.camera), "category_id": veh.coco_category_id,
                         "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0,
                         "label_id": b.id, "attributes": b.attributes})
    return {"info": {"description": f"LineMark vehicle boxes of {store.sequence}", "version": "1"},
            "images": images, "annotations": anns,
            "categories": [{"id": veh.coco_category_id, "name": veh.name, "supercategory": "vehicle"}]}


def export_polylines(store: LabelStore, frames: list[int]) -> dict:
    spec = store.spec
    out = []
    for f in frames:
        lab = store.get(f)
        out.append({
            "frame": f, "review": {"state": lab.review, "note": lab.note},
            "lines": [{"id": ln.id, "type": store.schema.by_id(ln.type_id).name, "type_id": ln.type_id,
                       "points_px": [list(p) for p in ln.points_px],
                       "points_ego_m": spec.bev_px_to_ego(list(ln.points_px))[:, :2].round(4).tolist() if ln.points_px else [],
                       "width_m": ln.width_m, "attributes": ln.attributes} for ln in lab.lines],
            "strokes": [{"class_id": s.class_id, "radius_px": s.radius_px, "points_px": [list(p) for p in s.points_px]}
                        for s in lab.strokes],
        })
    return {"format": POLY_FORMAT, "version": 1, "sequence": store.sequence, "schema": store.schema.name,
            "bev": {"height_px": spec.height_px, "width_px": spec.width_px, "m_per_px": spec.m_per_px,
                    "ego_u": spec.ego_u, "ego_v": spec.ego_v}, "frames": out}


def export_all(store: LabelStore, source, folder: Path) -> str:
    """Write masks, COCO and polylines of every labelled frame under ``folder``; returns a summary."""
    folder = Path(folder)
    frames = store.labelled_frames()
    for f in frames:
        ok, png = cv2.imencode(".png", store.mask(f))
        atomic_write_bytes(folder / "masks" / f"{f:06d}.png", png.tobytes())
    atomic_write_text(folder / COCO_FILE, json.dumps(export_coco(store, source.image_size, frames), indent=1))
    atomic_write_text(folder / POLY_FILE, json.dumps(export_polylines(store, frames), indent=1))
    return f"exported {len(frames)} labelled frame(s) to {folder}"


def _read_json(p: Path) -> dict:
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise L.LabelError(f"{p}: file not found") from None
    except json.JSONDecodeError as exc:
        raise L.LabelError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None


def parse_imports(store: LabelStore, folder: Path) -> dict[int, L.FrameLabels]:
    """frame -> labels content read from ``folder``'s polylines + COCO files (validated first)."""
    folder = Path(folder)
    poly = _read_json(folder / POLY_FILE)
    if poly.get("format") != POLY_FORMAT:
        raise L.LabelError(f"{folder / POLY_FILE}: field 'format' must be '{POLY_FORMAT}'")
    coco = _read_json(folder / COCO_FILE) if (folder / COCO_FILE).exists() else {"images": [], "annotations": []}
    frames: dict[int, dict] = {}
    for i, fr in enumerate(poly.get("frames", [])):
        try:
            f = int(fr["frame"])
        except (KeyError, TypeError, ValueError):
            raise L.LabelError(f"{folder / POLY_FILE}: field 'frames[{i}].frame' must be an integer") from None
        frames[f] = {"format": L.LABELS_FORMAT, "version": L.LABELS_VERSION, "frame": f,
                     "lines": [{**ln, "rev": 1} for ln in fr.get("lines", [])], "boxes": [],
                     "strokes": fr.get("strokes", []), "review": fr.get("review", {})}
    img = {im["id"]: im for im in coco.get("images", [])}
    for k, a in enumerate(coco.get("annotations", [])):
        im = img.get(a.get("image_id"))
        if im is None:
            raise L.LabelError(f"{folder / COCO_FILE}: field 'annotations[{k}].image_id' names no image")
        x, y, w, h = a["bbox"]
        f = int(im["frame"])
        d = frames.setdefault(f, {"format": L.LABELS_FORMAT, "version": L.LABELS_VERSION, "frame": f,
                                  "lines": [], "boxes": [], "strokes": [], "review": {}})
        d["boxes"].append({"id": a.get("label_id", f"b{k + 1}"), "camera": im["camera"], "xyxy": [x, y, x + w, y + h],
                           "attributes": a.get("attributes", {}), "rev": 1})
    out = {}
    for f, d in frames.items():
        if not 0 <= f < store.num_frames:
            raise L.LabelError(f"{folder}: frame {f} is outside this sequence (0..{store.num_frames - 1})")
        out[f] = L.labels_from_dict(d, store.schema, f"{folder} frame {f}")
    return out


def import_all(store: LabelStore, source, folder: Path) -> str:
    """Import ``folder`` into the store (every frame validated before any is written)."""
    content = parse_imports(store, folder)
    for f, lab in sorted(content.items()):
        store.apply(f, lambda cur, lab=lab: L.FrameLabels(frame=cur.frame, lines=lab.lines, boxes=lab.boxes, strokes=lab.strokes,
                                                          review=lab.review, note=lab.note, revision=cur.revision,
                                                          next_id=max(cur.next_id, lab.next_id)))
    return f"imported {len(content)} frame(s) from {folder}"

"""The 3D scene of one frame in metres: the ego car, the line landmarks on the ground and the
vehicles: ground-truth 3D boxes (solid) where the sequence has them, and the pipeline's detected
parked cars (wireframe), placed through their ground key point (``StudioResult.cars_m``: the point of
the car's side that faces the ego, which the boundary line runs through) with a nominal car size
(:data:`DETECTED_CAR_SIZE_M`), extending away from the ego and aligned with its heading, as the
boundary line is. A sequence without ground truth still shows its vehicles.

Everything is under the scene frame ``/scene3d`` (at :data:`layout.SCENE3D_ORIGIN`), whose axes are
the ego frame (x forward, y left, z up), so the drawing code works in ego metres directly.
"""

from __future__ import annotations

import numpy as np

from annotations import LabelSchema
from linemark.structures import LineDetections

ROOT = "/scene3d"
EGO_COLOR = (60, 120, 255)
DETECTED_COLOR = (40, 220, 120)
DETECTED_CAR_SIZE_M = (4.5, 1.8, 1.5)  # length, width, height of the nominal box drawn for a detection


def detected_car_boxes(cars_m: np.ndarray | None) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """(K, 2) ego-metre key points -> [(centre xyz, size lwh)]: a nominal car whose side nearest the ego
    lies on the key point (the centre half a width further out, on the key point's side)."""
    if cars_m is None:
        return []
    pts = np.asarray(cars_m, float).reshape(-1, 2)
    L, W, H = DETECTED_CAR_SIZE_M
    out = []
    for x, y in pts[np.all(np.isfinite(pts), axis=1)]:
        out.append(((float(x), float(y + np.copysign(W / 2, y)), H / 2), (L, W, H)))
    return out


def yaw_to_wxyz(yaw_rad: float) -> tuple[float, float, float, float]:
    return (float(np.cos(yaw_rad / 2)), 0.0, 0.0, float(np.sin(yaw_rad / 2)))


def line_segments_3d(lines: LineDetections, schema: LabelSchema, z: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2, 3) segment end points in ego metres and (N, 2, 3) uint8 colours of ``lines``."""
    n = len(lines)
    pts = np.zeros((n, 2, 3), np.float32)
    cols = np.zeros((n, 2, 3), np.uint8)
    for k in range(n):
        pts[k, :, :2] = lines.extent_m[k]
        pts[k, :, 2] = z
        c = schema.by_id(int(lines.type[k])).color if lines.accepted[k] else (255, 40, 40)
        cols[k] = np.asarray(c, np.uint8)
    return pts, cols


def gt_segments_3d(gt_lines, z: float = 0.01) -> np.ndarray:
    """(M, 2, 3) consecutive-point segments of the ground-truth polylines."""
    segs = []
    for ln in gt_lines or []:
        p = np.asarray(ln.points_m, np.float32)
        for a, b in zip(p[:-1], p[1:], strict=True):
            segs.append([[a[0], a[1], z], [b[0], b[1], z]])
    return np.asarray(segs, np.float32).reshape(-1, 2, 3)


class Scene3D:
    """Draws one frame's 3D scene into a client's ``scene`` (replacing the previous frame's nodes)."""

    def __init__(self, scene, origin, footprint, schema: LabelSchema):
        self.scene = scene
        self.schema = schema
        self.frame = scene.add_frame(ROOT, show_axes=False, position=origin)
        scene.add_grid(f"{ROOT}/grid", width=30.0, height=30.0, cell_size=1.0, section_size=5.0, position=(0, 0, -0.01))
        scene.add_box(f"{ROOT}/ego", color=EGO_COLOR, dimensions=(footprint.length_m, footprint.width_m, 1.45),
                      position=(0.0, 0.0, 0.725), opacity=0.85)
        scene.add_frame(f"{ROOT}/ego_axes", axes_length=1.0, axes_radius=0.04, position=(0, 0, 1.5))
        self._vehicles: list = []
        self._detected: list = []

    def update(self, lines: LineDetections | None, gt, show_gt: bool, cars_m: np.ndarray | None = None) -> None:
        sc = self.scene
        if lines is not None and len(lines):
            pts, cols = line_segments_3d(lines, self.schema)
            sc.add_line_segments(f"{ROOT}/lines", pts, cols, thickness=4.0, thickness_units="screen")
        else:
            sc.add_line_segments(f"{ROOT}/lines", np.zeros((1, 2, 3), np.float32), (0, 0, 0), thickness=0.0,
                                 visible=False)
        gsegs = gt_segments_3d(getattr(gt, "lines", None)) if (show_gt and gt is not None) else np.zeros((0, 2, 3))
        if len(gsegs):
            sc.add_line_segments(f"{ROOT}/gt_lines", gsegs, (240, 240, 240), thickness=1.5, thickness_units="screen")
        else:
            sc.add_line_segments(f"{ROOT}/gt_lines", np.zeros((1, 2, 3), np.float32), (0, 0, 0), visible=False)
        vehicles = list(getattr(gt, "vehicles_3d", None) or []) if gt is not None else []
        handles = []
        for k, v in enumerate(vehicles):
            c = np.asarray(v.center_m, float).reshape(-1)
            size = np.asarray(v.size_m, float).reshape(-1)
            name = f"{ROOT}/vehicles/{k}"
            zc = c[2] if len(c) > 2 else size[2] / 2
            handles.append(sc.add_box(name, color=(255, 80, 40) if v.parked else (255, 200, 40),
                                      dimensions=tuple(size[:3]), position=(c[0], c[1], zc),
                                      wxyz=yaw_to_wxyz(float(v.yaw_rad)), opacity=0.6))
        for h in self._vehicles[len(handles):]:
            h.remove()
        self._vehicles = handles
        det = []
        for k, (centre, size) in enumerate(detected_car_boxes(cars_m)):
            det.append(sc.add_box(f"{ROOT}/detected/{k}", color=DETECTED_COLOR, dimensions=size, position=centre,
                                  wireframe=True))
        for h in self._detected[len(det):]:
            h.remove()
        self._detected = det

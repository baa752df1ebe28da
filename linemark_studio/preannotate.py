"""Pre-annotation: turn the pipeline's output for a frame into editable labels (then correct them).

Accepted filtered lines become two-vertex polylines over their visible extent (BEV pixels, the
type's default width and attributes); vehicle boxes above ``min_score`` become box labels.
"""

from __future__ import annotations

import numpy as np

from annotations import LabelSchema
from linemark.geometry.rig import CAMERA_ORDER
from linemark_studio import labels as L


def labels_from_result(labels: L.FrameLabels, res, source, schema: LabelSchema, min_score: float = 0.5
                       ) -> L.FrameLabels:
    """``labels`` plus the lines and boxes of the pipeline result ``res`` (a StudioResult)."""
    spec = source.bev_spec
    lines = res.filtered_lines
    out = labels
    for k in range(len(lines)):
        if not lines.accepted[k]:
            continue
        t = schema.by_id(int(lines.type[k]))
        px = spec.ego_to_bev_px(lines.extent_m[k])
        if not np.all(np.isfinite(px)):
            continue
        out, _ = L.add_line(out, t.id, px.tolist(), t.default_width_m, t.default_attributes())
    v = res.vehicles
    w, h = source.image_size
    for k in range(len(v)):
        if v.scores[k] < min_score:
            continue
        x0, y0, x1, y1 = np.clip(v.boxes_xyxy[k], [0, 0, 0, 0], [w, h, w, h]).tolist()
        if x1 - x0 < 2 or y1 - y0 < 2:
            continue
        out, _ = L.add_box(out, CAMERA_ORDER[int(v.camera[k])].value, (x0, y0, x1, y1),
                           {"parked": bool(v.parked[k])})
    return out

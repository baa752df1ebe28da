"""Must-show 1: real surround-view sets stitched in their own BEV layouts.

* neozhaoliang_svs: the calibration cloth's straight edges land within 3 px of their nominal
  positions (SOURCE.md / bev_params.yaml: x = 300/480/720/900, y = 300/500/1100/1300 px at 1 cm/px).
* pjlab_fisheye_road, pjlab_ocam_garage: painted lines that cross a camera seam are straight
  (RMS residual of a line fit <= 2 px).

Set ``LINEMARK_DEBUG_DIR`` to write the stitched BEVs there for a look.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from _geometry_realdata import edge_positions, line_centres, line_fit_rms, realdata_set

from linemark.geometry.importers import import_rig
from linemark.geometry.stitch import Stitcher

pytestmark = [pytest.mark.realdata, pytest.mark.slow]

# (name, nominal position in pixel-centre coordinates, 'v' = edge at constant u, sample span,
#  brighter side): the outer edges have a white hem outside the printed pattern, the inner ones do not
CLOTH_EDGES = [
    ("x=300", 299.5, "v", (340, 1260), -1), ("x=900", 899.5, "v", (340, 1260), +1),
    ("x=480", 479.5, "v", (540, 1060), 0), ("x=720", 719.5, "v", (540, 1060), 0),
    ("y=300", 299.5, "u", (340, 860), -1), ("y=1300", 1299.5, "u", (340, 860), +1),
    ("y=500", 499.5, "u", (520, 680), 0), ("y=1100", 1099.5, "u", (520, 680), 0),
]


def stitch_native(root: Path, name: str) -> tuple[Stitcher, np.ndarray]:
    imp = import_rig(realdata_set(root, name))
    images = {}
    for cam, path in imp.images.items():
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        assert img is not None, path
        images[cam] = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    st = Stitcher(imp.rig, imp.bev)
    bev = st.stitch(images)
    debug = os.environ.get("LINEMARK_DEBUG_DIR")
    if debug:
        Path(debug).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(Path(debug) / f"{name}_bev.png"), cv2.cvtColor(bev, cv2.COLOR_RGB2BGR))
    return st, bev


def test_neozhaoliang_cloth_edges(realdata):
    st, bev = stitch_native(realdata, "neozhaoliang_svs")
    assert bev.shape == (1600, 1200, 3)
    gray = cv2.cvtColor(bev, cv2.COLOR_RGB2GRAY)
    report = {}
    for name, nominal, along, span, bright in CLOTH_EDGES:
        err = edge_positions(gray, nominal, along, span, bright, search=6) - nominal
        report[name] = float(np.median(err))
    print("cloth edge offsets (px):", {k: round(v, 2) for k, v in report.items()})
    assert all(abs(v) <= 3.0 for v in report.values()), report


LINES = {
    # (set, line, channel, column window, rows): every line runs through two cameras and a seam
    "road left edge line": ("pjlab_fisheye_road", "white", (100, 220), range(5, 995)),
    "road right edge line": ("pjlab_fisheye_road", "white", (640, 760), range(5, 995)),
    "garage left yellow line": ("pjlab_ocam_garage", "yellow", (150, 230), range(2, 330)),
    "garage box right yellow line": ("pjlab_ocam_garage", "yellow", (560, 660), range(2, 330)),
    "garage right white line": ("pjlab_ocam_garage", "white", (650, 730), range(460, 995)),
}


@pytest.fixture(scope="module")
def pjlab(realdata):
    return {name: stitch_native(realdata, name) for name in ("pjlab_fisheye_road", "pjlab_ocam_garage")}


@pytest.mark.parametrize("line", list(LINES))
def test_painted_lines_straight_across_seams(pjlab, line):
    name, channel, urange, rows = LINES[line]
    st, bev = pjlab[name]
    f = bev.astype(np.float32)
    img = f.mean(axis=2) if channel == "white" else (f[:, :, 0] + f[:, :, 1]) / 2 - f[:, :, 2]
    v, u = line_centres(img, urange, rows)
    assert len(v) > 0.6 * len(rows), f"{line}: stripe found in only {len(v)} rows"
    _, _, rms, inliers = line_fit_rms(v, u)
    vi, ui = v.astype(int), np.rint(u).astype(int)
    cams = set(st.weights[:, vi, ui].argmax(axis=0).tolist())
    seam = ((st.weights[:, vi, ui] > 0).sum(axis=0) == 2).sum()
    print(f"{line}: RMS {rms:.2f} px over {len(v)} rows, inliers {inliers:.2f}, cameras {sorted(cams)}, "
          f"{seam} samples in a seam band")
    assert len(cams) >= 2 and seam >= 20, "the line must cross a seam"
    assert inliers >= 0.9
    assert rms <= 2.0

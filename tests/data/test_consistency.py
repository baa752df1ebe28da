"""Issue 3, "Must show" 1: GT lines land on their painted pixels (fisheye views and the stitched BEV),
vehicle boxes fit the rendered silhouettes."""

from __future__ import annotations

import numpy as np
import pytest

from linemark.data.consistency import (
    alone_silhouette_boxes,
    bev_line_offsets,
    box_iou_vs_silhouette,
    fisheye_line_offsets,
    iou_xyxy,
    silhouette_boxes,
)
from linemark.geometry.rig import CAMERA_ORDER

FRAMES = (0, 20)


@pytest.fixture(scope="module")
def frames(scene_640):
    return [scene_640.render(i) for i in FRAMES]


def test_gt_lines_land_on_paint_in_the_stitched_bev(scene_640, frames):
    stitch = pytest.importorskip("linemark.geometry.stitch")
    st = stitch.Stitcher(scene_640.rig, scene_640.bev_spec)
    offs = np.concatenate([bev_line_offsets(st.stitch([f.images[c] for c in CAMERA_ORDER]), f.gt, scene_640.bev_spec)
                           for f in frames])
    assert len(offs) > 100
    assert abs(offs.mean()) <= 0.5 and np.median(np.abs(offs)) <= 0.5 and np.percentile(np.abs(offs), 90) <= 1.0


def test_gt_lines_land_on_paint_in_each_fisheye_view(scene_640, frames):
    per_cam = {}
    for c in CAMERA_ORDER:
        per_cam[c] = np.concatenate([fisheye_line_offsets(f.images[c], f.ids[c], scene_640.luts[c].floor_mask,
                                                          scene_640.rig[c], f.gt) for f in frames])
    for c, o in per_cam.items():
        assert len(o) >= 15, c
        assert np.median(np.abs(o)) <= 1.0 and abs(o.mean()) <= 1.0, (c, o.mean())


def test_mask_matches_the_painted_pixels_of_the_bev(scene_640, frames):
    stitch = pytest.importorskip("linemark.geometry.stitch")
    st = stitch.Stitcher(scene_640.rig, scene_640.bev_spec)
    f = frames[0]
    bev = st.stitch([f.images[c] for c in CAMERA_ORDER]).astype(float)
    paint = (bev[..., 0] + bev[..., 1]) / 2
    ego = scene_640.bev_spec.pixel_grid_ego()
    near = (np.abs(ego[..., 0]) < 6.0) & (np.abs(ego[..., 1]) < 5.0) & ~scene_640.bev_spec.footprint_mask(
        scene_640.rig.footprint, 0.3)
    line, floor = (f.gt.bev_mask > 0) & near, (f.gt.bev_mask == 0) & near
    assert line.sum() > 200
    assert np.median(paint[line]) > np.median(paint[floor]) + 15  # paint is where the mask says


def test_vehicle_boxes_fit_the_rendered_silhouettes(scene_640, frames):
    for f in frames:
        vb = f.gt.vehicles_2d
        assert len(vb) >= 5
        ref = alone_silhouette_boxes(f.gt, f.faces, scene_640.luts, f.T_world_ego)
        assert (iou_xyxy(vb.boxes_xyxy, ref) >= 0.95).all()
        iou, enclosed = box_iou_vs_silhouette(f.gt, f.ids)
        assert enclosed.all()  # every visible vehicle pixel lies inside its box
        clear = f.gt.occlusion == 0
        assert (iou[clear] >= 0.95).all()
        for ci, c in enumerate(CAMERA_ORDER):
            sel = np.flatnonzero(vb.camera == ci)
            np.testing.assert_allclose(f.gt.visible_xyxy[sel], silhouette_boxes(f.ids[c], vb.track_id[sel]))

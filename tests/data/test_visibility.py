"""Paint the stitched BEV shows covered by parked cars (linemark/data/visibility.py) and its use in scoring."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from linemark.data.ground_truth import GtLine, GtVehicle
from linemark.data.visibility import PaintVisibility, hidden_by_vehicles
from linemark.eval.matching import MatchRule, frame_segments
from linemark.geometry.bev import BevSpec
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.landmarks import LandmarkType, MaskClass


def test_hidden_by_vehicles_slab_test():
    cam = np.array([[0.0, 1.0, 1.0]])
    car = GtVehicle(1, [0.0, 4.0, 0.75], [4.0, 1.8, 1.5], 0.0)
    g = np.array([[0.0, 6.0], [0.0, 2.5], [6.0, 1.0], [0.0, 4.0]])   # behind the car, before it, aside, under it
    hid = hidden_by_vehicles(g, np.repeat(cam, 4, 0), [car])
    assert hid.tolist() == [True, False, False, True]
    assert hidden_by_vehicles(np.zeros((0, 2)), np.zeros((0, 3)), [car]).shape == (0,)


@pytest.fixture(scope="module")
def scene():
    spec = BevSpec()                                   # 600 x 480 at 3 cm/px
    vis = PaintVisibility(synthetic_rig((640, 480)), spec)
    line = GtLine(7, LandmarkType.PARKING, np.array([[-3.0, 6.0], [3.0, 6.0]]), width_m=0.15, role="longitudinal")
    mask = np.zeros(spec.shape, np.uint8)
    (u0, v0), (u1, v1) = np.rint(spec.ego_to_bev_px(line.points_m)).astype(int)
    cv2.line(mask, (u0, v0), (u1, v1), int(MaskClass.PARKING), 5)
    car = GtVehicle(1, [0.0, 4.2, 0.75], [6.5, 1.8, 1.5], 0.0)   # parked between the ego and the line
    return spec, vis, line, mask, car


def test_paint_behind_a_parked_car_is_hidden(scene):
    spec, vis, line, mask, car = scene
    paint = mask > 0
    assert vis.hidden(mask, [car])[paint].mean() > 0.9
    assert not vis.hidden(mask, []).any()
    far_car = GtVehicle(2, [0.0, -4.2, 0.75], [6.5, 1.8, 1.5], 0.0)   # on the other side: hides nothing here
    assert not vis.hidden(mask, [far_car])[paint].any()
    vm = vis.visible_mask(mask, [car])
    assert (vm[paint] == 0).mean() > 0.9 and mask[paint].all()          # the input is not modified
    assert vis.visible_mask(mask, []) is mask


def test_a_line_seen_only_behind_cars_is_not_eligible(scene):
    spec, vis, line, mask, car = scene
    gt = SimpleNamespace(lines=[line], bev_mask=mask, vehicles_3d=[car])
    hidden = frame_segments(gt, spec, MatchRule(), vis)[0]
    counted = frame_segments(gt, spec, MatchRule(count_hidden_paint=True), vis)[0]
    no_vis = frame_segments(gt, spec, MatchRule(), None)[0]
    assert hidden.visible_m < MatchRule().min_visible_m <= counted.visible_m
    assert counted.visible_m == pytest.approx(no_vis.visible_m) and counted.visible_m > 5.5
    clear = frame_segments(SimpleNamespace(lines=[line], bev_mask=mask, vehicles_3d=[]), spec, MatchRule(), vis)[0]
    assert clear.visible_m == pytest.approx(counted.visible_m)


def test_the_stitcher_must_match_the_spec():
    from linemark.geometry.stitch import Stitcher

    rig = synthetic_rig((640, 480))
    with pytest.raises(ValueError, match="stitcher"):
        PaintVisibility(rig, BevSpec(), Stitcher(rig, BevSpec().scaled_to(240, 192)))

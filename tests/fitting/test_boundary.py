"""Stationary-vehicle boundary line (linemark/fitting/boundary.py)."""

import dataclasses

import numpy as np
import pytest

from linemark.fitting.boundary import associate_views, fit_boundary, vehicle_keypoints
from linemark.fitting.config import FittingConfig
from linemark.geometry.bev import BevSpec
from linemark.geometry.ipm import ground_to_pixel
from linemark.geometry.rig import CAMERA_ORDER, CameraName
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.landmarks import LandmarkType
from linemark.structures import VehicleBoxes

RIG = synthetic_rig((640, 480))
SPEC = BevSpec()


def boxes_at(points_by_cam, parked=True, score=1.0):
    """Boxes whose bottom mid-point is the image of the given ego ground point, per camera."""
    b, cams = [], []
    for cam, pts in points_by_cam.items():
        px = ground_to_pixel(RIG[cam], np.asarray(pts, float))
        for u, v in px:
            assert np.isfinite(u), "test point outside the camera"
            b.append([u - 30, v - 40, u + 30, v])
            cams.append(CAMERA_ORDER.index(CameraName(cam)))
    n = len(b)
    return VehicleBoxes(np.array(b), np.full(n, score), np.array(cams), parked=np.full(n, parked))


def test_keypoints_are_ipm_of_bottom_mid():
    pts, cams = vehicle_keypoints(boxes_at({"left": [[0.5, 3.0]]}), RIG, FittingConfig())
    assert pts == pytest.approx(np.array([[0.5, 3.0]]), abs=0.01)   # tabulated IPM
    assert cams.tolist() == [2]


def test_contact_keypoint_wins_over_bottom_mid_and_works_on_cut_boxes():
    vb = boxes_at({"left": [[0.5, 3.0], [2.0, 4.0]]})
    kp = ground_to_pixel(RIG["left"], np.array([[0.5, 2.5], [2.0, 3.2]]))
    kp[1] = np.nan                                            # unknown: skipped (the source has contacts)
    b = vb.boxes_xyxy.copy()
    b[0, 3] = 480                                             # cut by the image border: only the contact is usable
    vb = VehicleBoxes(b, vb.scores, vb.camera, parked=vb.parked, contact_uv=kp)
    pts, _ = vehicle_keypoints(vb, RIG, FittingConfig())
    assert pts == pytest.approx(np.array([[0.5, 2.5]]), abs=0.02)
    # a source without any contact points (older sequences) uses the bottom mid-point of uncut boxes
    legacy = VehicleBoxes(b, vb.scores, vb.camera, parked=vb.parked)
    pts, _ = vehicle_keypoints(legacy, RIG, FittingConfig())
    assert pts == pytest.approx(np.array([[2.0, 4.0]]), abs=0.02)


def test_multiview_association_25cm():
    pts = np.array([[1.0, 3.0], [1.1, 3.1], [1.0, 3.0], [5.0, 3.0]])
    cams = np.array([2, 0, 2, 2])
    cars = associate_views(pts, cams, 0.25)
    # 0 and 1 are different cameras within 25 cm -> merged; 2 is the same camera as 0 but within
    # 25 cm of 1 (other camera) -> merged too; 3 is far
    assert len(cars) == 2
    far = associate_views(np.array([[1.0, 3.0], [1.0, 3.3]]), np.array([2, 0]), 0.25)
    assert len(far) == 2
    same_cam = associate_views(np.array([[1.0, 3.0], [1.0, 3.1]]), np.array([2, 2]), 0.25)
    assert len(same_cam) == 2


def test_boundary_through_nearest_cars_parallel_to_heading():
    vb = boxes_at({"left": [[-2.0, 3.0], [1.0, 3.1], [3.0, 4.5]], "right": [[0.0, -2.5], [2.5, -2.6]]})
    lines = fit_boundary(vb, RIG, SPEC, FittingConfig())
    assert len(lines) == 2
    from linemark.fitting.lines import to_detections
    det = to_detections(lines, SPEC)
    assert np.all(det.type == int(LandmarkType.VEHICLE_BOUNDARY))
    assert np.allclose(det.heading_rad, 0)
    left = det[det.lateral_m > 0]
    right = det[det.lateral_m < 0]
    assert left.lateral_m[0] == pytest.approx(3.05, abs=0.01)     # mean of 3.0 and 3.1; 5.5 is > 1 m farther out
    pad = FittingConfig().boundary_extent_pad_m
    assert left.extent_m[0, :, 0].min() == pytest.approx(-2.0 - pad, abs=0.01)
    assert left.extent_m[0, :, 0].max() == pytest.approx(1.0 + pad, abs=0.01)
    assert right.lateral_m[0] == pytest.approx(-2.55, abs=0.01)


def test_moving_and_low_score_boxes_ignored():
    assert fit_boundary(boxes_at({"left": [[0.0, 3.0]]}, parked=False), RIG, SPEC, FittingConfig()) == []
    assert fit_boundary(boxes_at({"left": [[0.0, 3.0]]}, score=0.2), RIG, SPEC, FittingConfig()) == []
    assert fit_boundary(VehicleBoxes.empty(), RIG, SPEC, FittingConfig()) == []


def test_ground_lut_matches_exact_ipm():
    from linemark.fitting.boundary import GroundLut
    from linemark.geometry.ipm import pixel_to_ground
    cam = RIG["left"]
    rng = np.random.default_rng(0)
    w, h = cam.image_size
    px = np.stack([rng.uniform(0, w, 300), rng.uniform(h * 0.55, h, 300)], 1)
    exact = pixel_to_ground(cam, px)[:, :2]
    approx = GroundLut(cam)(px)
    ok = np.all(np.isfinite(exact), 1) & (np.linalg.norm(exact, axis=1) < 8)
    assert ok.sum() > 100
    assert np.abs(approx[ok] - exact[ok]).max() < 0.02      # < 2 cm within 8 m


def test_ground_truth_and_fitting_share_one_boundary_definition():
    # the ground-truth line (linemark.data.labels, from true key points) is what the fitting gives from
    # perfect detections of the same cars: same row, same lateral offset, same extent
    from linemark.data.ground_truth import GtVehicle
    from linemark.data.labels import contact_point_m, vehicle_boundary_lines

    cars = [GtVehicle(1, [-4.0, 5.6, 0.75], [4.6, 1.8, 1.5], np.pi / 2), GtVehicle(2, [-1.2, 5.9, 0.75], [4.6, 1.8, 1.5], -np.pi / 2),
            GtVehicle(3, [1.5, 6.5, 0.75], [4.6, 1.8, 1.5], np.pi / 2),   # 0.9 m farther out: in the row
            GtVehicle(4, [2.0, 8.0, 0.75], [4.6, 1.8, 1.5], np.pi / 2),   # 2.4 m farther out: not in the row
            GtVehicle(5, [1.0, -4.0, 0.75], [4.5, 1.9, 1.5], 0.0)]         # parallel-parked on the right
    x_min, x_max, y_min, y_max = SPEC.extent_m
    gt = {round(float(ln.points_m[0, 1]), 3): ln.points_m for ln in
          vehicle_boundary_lines(cars, (x_min, x_max), min(12.0, max(-y_min, y_max)), footprint=RIG.footprint)}
    left = [contact_point_m(c) for c in cars[:4]]
    vb = boxes_at({"left": [[p[0], p[1]] for p in left], "right": [list(contact_point_m(cars[4])[:2])]})
    from linemark.fitting.lines import to_detections
    det = to_detections(fit_boundary(vb, RIG, SPEC, FittingConfig()), SPEC)
    assert len(det) == len(gt) == 2
    for k in range(len(det)):
        y = min(gt, key=lambda g: abs(g - det.lateral_m[k]))
        assert det.lateral_m[k] == pytest.approx(y, abs=0.02)
        np.testing.assert_allclose(np.sort(det.extent_m[k, :, 0]), np.sort(gt[y][:, 0]), atol=0.03)


def test_boundary_lines_shorter_than_the_minimum_length_are_dropped():
    # a car whose key point is just beyond the BEV's end gives a line of a few cm inside the BEV
    from linemark.fitting.fit import fit_frame
    from linemark.structures import BevMasks

    x_max = SPEC.extent_m[1]
    probs = np.zeros((4, *SPEC.shape), np.float32)
    probs[0] = 1
    masks = BevMasks(probs=probs, labels=np.zeros(SPEC.shape, np.uint8))       # no painted line
    near_end = boxes_at({"front": [[x_max + 0.6, 3.0]]})
    # 0.3 m inside the BEV: kept with a shorter minimum, dropped by the default (1 m), also in fit_frame
    assert len(fit_boundary(near_end, RIG, SPEC, FittingConfig(min_line_length_m=0.2))) == 1
    assert len(fit_boundary(near_end, RIG, SPEC, FittingConfig())) == 0
    assert len(fit_frame(masks, near_end, RIG, SPEC, FittingConfig())) == 0      # dropped: < min_line_length_m
    inside = boxes_at({"front": [[x_max - 1.0, 3.0]]})
    assert len(fit_frame(masks, inside, RIG, SPEC, FittingConfig())) == 1
    # with noisy key points (a noise model: the network's) the boundary line's own minimum, 2 m: one car's line is
    # 2 pads = 1.8 m long, dropped; exact key points (ground truth) keep min_line_length_m
    from linemark.fitting.boundary import boundary_detections

    one, two = np.array([[0.0, 3.0]]), np.array([[-1.2, 3.0], [1.3, 3.1]])
    noisy = FittingConfig(keypoint_std_m=(0.5, 0.5, 0.3, 0.3))
    assert len(boundary_detections(one, SPEC, 0.95, FittingConfig())) == 1
    assert len(boundary_detections(one, SPEC, 0.95, noisy)) == 0
    assert len(boundary_detections(two, SPEC, 0.95, noisy)) == 1              # 2.5 + 1.8 = 4.3 m
    assert len(boundary_detections(one, SPEC, 0.95, FittingConfig(keypoint_std_m=noisy.keypoint_std_m,
                                                                  boundary_min_length_m=1.0))) == 1
    assert len(boundary_detections(one, SPEC, 0.95, FittingConfig(min_line_length_m=2.0))) == 0
    with pytest.raises(Exception, match="boundary_min_length_m"):
        FittingConfig(boundary_min_length_m=0.0)


def test_boundary_outward_calibration_moves_both_lines_away_from_the_ego():
    from linemark.errors import ConfigError
    from linemark.fitting.lines import to_detections

    vb = boxes_at({"left": [[-2.0, 3.0], [1.0, 3.1]], "right": [[0.0, -2.5], [2.5, -2.6]]})
    base = to_detections(fit_boundary(vb, RIG, SPEC, FittingConfig()), SPEC)
    moved = to_detections(fit_boundary(vb, RIG, SPEC, FittingConfig(boundary_outward_m=0.2)), SPEC)
    assert sorted(moved.lateral_m) == pytest.approx(sorted([-2.55 - 0.2, 3.05 + 0.2]), abs=0.01)
    assert np.allclose(moved.heading_rad, 0) and np.allclose(moved.extent_m[:, :, 0], base.extent_m[:, :, 0])
    for bad in (float("nan"), 2.5):
        with pytest.raises(ConfigError, match="boundary_outward_m"):
            FittingConfig(boundary_outward_m=bad)


def test_associate_views_weighted_mean_and_variance():
    pts = np.array([[1.0, 3.0], [1.0, 3.2], [5.0, 3.0]])
    cams = np.array([2, 0, 2])
    var = np.array([0.04, 0.16, 0.09])
    xy, v = associate_views(pts, cams, 0.25, var)
    merged = np.argmin(np.abs(xy[:, 0] - 1.0))
    # inverse-variance weights 25 and 6.25: y = (25 * 3.0 + 6.25 * 3.2) / 31.25
    assert xy[merged] == pytest.approx([1.0, 3.04])
    assert v[merged] == pytest.approx(1.0 / 31.25)
    assert v[1 - merged] == pytest.approx(0.09)
    # without variances: the plain mean, as before
    assert associate_views(pts, cams, 0.25)[merged] == pytest.approx([1.0, 3.1])


def test_view_gate_along_and_across_merges_one_cars_two_views_only():
    from linemark.fitting.boundary import view_groups

    # a car seen by the left camera at y 3.0 and by the front camera 0.6 m inward; its row neighbour 2.5 m along
    pts = np.array([[1.0, 3.0], [1.1, 2.4], [3.5, 3.0]])
    cams = np.array([2, 0, 0])
    assert view_groups(pts, cams, 0.25) is None                          # beyond the paper's 25 cm radius
    lab = view_groups(pts, cams, 0.25, along_m=1.0, across_m=1.2)
    assert lab[0] == lab[1] != lab[2]                                     # not the neighbour 2.5 m along
    # one camera's two key points never merge, whatever the gate
    assert view_groups(pts, np.array([0, 0, 0]), 0.25, along_m=1.0, across_m=1.2) is None
    # both gate sizes are needed for the box gate
    assert view_groups(pts, cams, 0.25, along_m=1.0, across_m=0.0) is None


def test_best_merge_keeps_the_view_with_the_smallest_variance():
    from linemark.fitting.boundary import _merge_views

    pts = np.array([[1.0, 3.0], [1.1, 2.4], [3.5, 3.0], [3.4, 3.1]])
    lab = np.array([0, 0, 1, 1])
    var = np.array([0.01, 0.09, 0.04, 0.04])
    xy, v = _merge_views(pts, lab, var, best=True)
    assert xy.tolist() == [[1.0, 3.0], [3.5, 3.0]]                        # equal variances: the first view
    assert v.tolist() == [0.01, 0.04]
    xy_mean, _ = _merge_views(pts, lab, var)                              # the weighted mean is pulled inward
    assert xy_mean[0, 1] == pytest.approx((3.0 / 0.01 + 2.4 / 0.09) / (1 / 0.01 + 1 / 0.09))


@pytest.mark.parametrize("field,value", [("boundary_merge", "median"), ("boundary_assoc_along_m", -1.0),
                                         ("boundary_assoc_across_m", float("inf"))])
def test_view_gate_fields_are_validated(field, value):
    from linemark.errors import ConfigError

    with pytest.raises(ConfigError, match=field):
        FittingConfig(**{field: value})


def test_keypoint_variance_grows_beyond_the_reference_distance():
    from linemark.fitting.boundary import keypoint_variance

    v = keypoint_variance(np.array([[0.0, 3.0], [6.0, 8.0]]), np.array([0.2, 0.5]), 4.0)
    assert v == pytest.approx([0.04, (0.5 * 10.0 / 4.0) ** 2])


def test_parked_cars_weight_views_by_camera_noise():
    from linemark.fitting.boundary import parked_cars

    # one car seen by the left camera at y 3.0 and by the front camera 0.2 m off (within the 0.25 m association)
    vb = boxes_at({"left": [[2.0, 3.0]], "front": [[2.0, 3.2]]})
    cfg = FittingConfig(keypoint_std_m=(0.6, 0.6, 0.2, 0.2))         # every camera (keypoint_cameras None)
    assert parked_cars(vb, RIG, FittingConfig())[1] is None           # no noise model: plain means
    xy, var = parked_cars(vb, RIG, cfg)
    assert len(xy) == 1
    w_side, w_front = 1 / 0.2 ** 2, 1 / 0.6 ** 2
    assert xy[0, 1] == pytest.approx((w_side * 3.0 + w_front * 3.2) / (w_side + w_front), abs=0.01)
    assert var[0] == pytest.approx(1 / (w_side + w_front), rel=0.05)
    # the front camera left out: the left camera's key point alone
    xy2, var2 = parked_cars(vb, RIG, FittingConfig(keypoint_std_m=(0.56, 0.56, 0.30, 0.30), keypoint_cameras=("left", "right")))
    assert xy2 == pytest.approx(np.array([[2.0, 3.0]]), abs=0.01)
    assert var2 == pytest.approx([0.30 ** 2])           # the side-camera std, within 4 m
    assert len(parked_cars(VehicleBoxes.empty(), RIG, cfg)[0]) == 0


def test_lateral_metres_per_pixel_is_the_ipms_slope_across_the_ego():
    from linemark.fitting.boundary import keypoints_to_ground, lateral_m_per_px
    from linemark.geometry.ipm import pixel_to_ground

    pts = {"left": [[0.0, 3.0], [3.0, 4.0]], "front": [[4.0, 2.5]]}
    for cam, p in pts.items():
        px = ground_to_pixel(RIG[cam], np.asarray([[x, y, 0.0] for x, y in p]))
        c = np.full(len(px), CAMERA_ORDER.index(CameraName(cam)))
        got = lateral_m_per_px(RIG, px, c)
        d = [(pixel_to_ground(RIG[cam], px + o)[:, 1] - pixel_to_ground(RIG[cam], px - o)[:, 1]) / 2
             for o in (np.array([1.0, 0.0]), np.array([0.0, 1.0]))]
        assert got == pytest.approx(np.sqrt((d[0] ** 2 + d[1] ** 2) / 2), rel=0.1)
        assert np.isfinite(keypoints_to_ground(RIG, px, c)).all()
    # farther from the camera one pixel covers more ground; off the image: NaN
    left = CAMERA_ORDER.index(CameraName.LEFT)
    near, far = lateral_m_per_px(RIG, ground_to_pixel(RIG["left"], np.array([[0.0, 2.0, 0.0], [0.0, 5.0, 0.0]])),
                                 np.array([left, left]))
    assert far > 2 * near
    assert np.isnan(lateral_m_per_px(RIG, np.array([[-50.0, -50.0]]), np.array([left]))).all()


def test_spread_std_reads_the_table_at_spread_times_metres_per_pixel():
    from linemark.fitting.boundary import lateral_m_per_px, spread_std_m

    left = CAMERA_ORDER.index(CameraName.LEFT)
    px = ground_to_pixel(RIG["left"], np.array([[0.0, 3.0, 0.0]] * 4))
    cam = np.full(4, left)
    mpp = lateral_m_per_px(RIG, px[:1], cam[:1])[0]
    table = ((0.1, 0.3), (0.05, 0.25))
    # x below the table, at its middle, beyond it, and no spread
    spread = np.array([0.05 / mpp, 0.2 / mpp, 1.0 / mpp, np.nan])
    got = spread_std_m(RIG, px, cam, spread, table)
    assert got[:3] == pytest.approx([0.05, 0.15, 0.25])
    assert np.isnan(got[3])


def test_parked_cars_take_a_refined_key_points_noise_from_its_spread():
    from linemark.fitting.boundary import lateral_m_per_px, parked_cars

    # two cars in the left camera, one with a refiner's spread, one without
    vb = boxes_at({"left": [[-1.0, 3.0], [2.0, 3.2]]})         # within 4 m: no growth
    vb = VehicleBoxes(vb.boxes_xyxy, vb.scores, vb.camera, parked=vb.parked,
                      contact_uv=np.stack([(vb.boxes_xyxy[:, 0] + vb.boxes_xyxy[:, 2]) / 2, vb.boxes_xyxy[:, 3]], 1),
                      contact_spread_px=[np.nan, 6.0])
    x = 6.0 * lateral_m_per_px(RIG, vb.contact_uv[1:].astype(float), vb.camera[1:])[0]
    table = ((0.0, 2 * x), (0.05, 0.15))                    # std 0.1 m at this spread
    base = FittingConfig(keypoint_std_m=(0.6, 0.6, 0.3, 0.3))
    _, var = parked_cars(vb, RIG, base)
    assert var == pytest.approx([0.09, 0.09])               # the camera's noise for both (no table)
    _, var = parked_cars(vb, RIG, FittingConfig(keypoint_std_m=(0.6, 0.6, 0.3, 0.3), keypoint_spread_std=table))
    assert var == pytest.approx([0.09, 0.01])
    off = FittingConfig(keypoint_std_m=(0.6, 0.6, 0.3, 0.3), keypoint_spread_std=table, keypoint_spread=False)
    assert parked_cars(vb, RIG, off)[1] == pytest.approx([0.09, 0.09])
    # a box with a non-finite coordinate is left out, and the spreads stay with their boxes
    bad = VehicleBoxes(np.r_[[[np.nan, 0, 1, 1]], vb.boxes_xyxy], np.r_[1.0, vb.scores], np.r_[2, vb.camera],
                       parked=np.r_[True, vb.parked], contact_uv=np.r_[[[1.0, 1.0]], vb.contact_uv],
                       contact_spread_px=np.r_[1.0, vb.contact_spread_px])
    assert parked_cars(bad, RIG, FittingConfig(keypoint_std_m=(0.6, 0.6, 0.3, 0.3), keypoint_spread_std=table))[1] \
        == pytest.approx([0.09, 0.01])


def test_parked_cars_say_which_cars_hold_a_refined_key_point():
    from linemark.fitting.boundary import parked_cars

    # a car seen by the left and the front camera (merged: its left key point is refined), and a car of its own
    vb = boxes_at({"left": [[2.0, 3.0], [-2.0, 3.0]], "front": [[2.0, 3.2]]})
    vb = VehicleBoxes(vb.boxes_xyxy, vb.scores, vb.camera, parked=vb.parked,
                      contact_uv=np.stack([(vb.boxes_xyxy[:, 0] + vb.boxes_xyxy[:, 2]) / 2, vb.boxes_xyxy[:, 3]], 1),
                      contact_spread_px=[5.0, np.nan, np.nan])
    cfg = FittingConfig(keypoint_std_m=(0.6, 0.6, 0.2, 0.2))
    xy, var, refined = parked_cars(vb, RIG, cfg, with_refined=True)
    assert len(xy) == 2
    assert refined[np.argmin(np.abs(xy[:, 0] - 2.0))] and not refined[np.argmin(np.abs(xy[:, 0] + 2.0))]
    xy2, var2 = parked_cars(vb, RIG, cfg)                   # the same cars without the flags
    assert xy2.tolist() == xy.tolist() and var2.tolist() == var.tolist()
    # without a noise model nothing counts as refined; no key point: empty
    assert parked_cars(vb, RIG, FittingConfig(), with_refined=True)[2].tolist() == [False, False]
    assert len(parked_cars(VehicleBoxes.empty(), RIG, cfg, with_refined=True)[2]) == 0


@pytest.mark.parametrize("field, value", [("keypoint_std_m", (0.3, 0.3, 0.3)), ("keypoint_std_m", (0.3, 0.0, 0.3, 0.3)),
                                          ("keypoint_cameras", ()), ("keypoint_cameras", ("left", "top")),
                                          ("keypoint_noise_ref_m", 0.0),
                                          ("keypoint_spread_std", ((0.1,), (0.1,))),
                                          ("keypoint_spread_std", ((0.2, 0.1), (0.1, 0.2))),
                                          ("keypoint_spread_std", ((0.1, 0.2), (0.1, 0.0))),
                                          ("keypoint_spread_std", ((0.1, 0.2), (0.1,)))])
def test_keypoint_config_is_checked(field, value):
    from linemark.errors import ConfigError

    with pytest.raises(ConfigError, match=field):
        FittingConfig(**{field: value})



def test_recentred_row_is_centred_on_the_row_not_on_its_most_inward_car():
    from linemark.fitting.boundary import boundary_from_cars
    from linemark.fitting.lines import to_detections

    # a row at y = 4.0 whose key points err by -0.6 .. +0.65 m: the anchored window (1.0 m from the nearest car,
    # 3.4 m) takes in 3.4 .. 4.4 and cuts off the two outward errors, so the line lands inward
    ys = [3.4, 3.8, 3.9, 4.1, 4.2, 4.45, 4.65]
    cars = np.array([[x, y] for x, y in zip(np.linspace(-6, 6, len(ys)), ys, strict=True)])
    def offset(cfg):
        return float(to_detections(boundary_from_cars(cars, SPEC, 0.95, cfg), SPEC).center_m[0, 1])
    noisy = (0.3, 0.3, 0.3, 0.3)
    anchored = offset(FittingConfig())                          # exact key points (no noise model): the shared rule
    assert anchored == pytest.approx(np.mean(ys[:5]))
    assert offset(FittingConfig(keypoint_std_m=noisy, boundary_recentre_m=0.0)) == pytest.approx(anchored)
    centred = offset(FittingConfig(keypoint_std_m=noisy, boundary_recentre_m=0.7))  # 3.9 +- 0.7: six cars, then 4.0 +- 0.7: all
    assert centred == pytest.approx(np.mean(ys))
    assert abs(centred - 4.0) < abs(anchored - 4.0)
    # a second row 3 m further out stays out of either window
    both = np.concatenate([cars, [[0.0, 7.2], [3.0, 7.3]]])
    assert float(to_detections(boundary_from_cars(both, SPEC, 0.95, FittingConfig(keypoint_std_m=noisy, boundary_recentre_m=0.7)),
                               SPEC).center_m[0, 1]) == pytest.approx(centred)
    with pytest.raises(Exception, match="boundary_recentre_m"):
        FittingConfig(boundary_recentre_m=-0.1)
    # with a noise floor: a row anchored at a precise car keeps the anchored row, one anchored at a noisy car is
    # re-centred (the anchor is the nearest car, 3.4; the others' noise does not decide)
    gated = FittingConfig(keypoint_std_m=noisy, boundary_recentre_m=0.7, boundary_recentre_min_std_m=0.1)
    def offset_var(cfg, anchor_std, others_std):
        var = np.full(len(cars), others_std ** 2)
        var[0] = anchor_std ** 2
        lines = boundary_from_cars(cars, SPEC, 0.95, cfg, var)
        return float(to_detections(lines, SPEC).center_m[0, 1])
    assert offset_var(gated, 0.05, 0.05) == pytest.approx(anchored)
    assert offset_var(gated, 0.05, 0.3) == pytest.approx(np.average(ys[:5], weights=[400] + [1 / 0.09] * 4))
    assert offset_var(gated, 0.3, 0.3) == pytest.approx(centred)
    assert offset_var(dataclasses.replace(gated, boundary_recentre_min_std_m=None), 0.05, 0.05) == pytest.approx(centred)
    with pytest.raises(Exception, match="boundary_recentre_min_std_m"):
        FittingConfig(boundary_recentre_min_std_m=-0.1)

"""Paper eq. 1-2: the ground homography G1..G8, against cv2, and the pose recovered from it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from linemark.errors import CalibrationError
from linemark.geometry.homography import (
    apply_homography,
    pose_from_ground_homography,
    refine_pose_to_homography,
    reprojection_rms,
    solve_homography,
)
from linemark.geometry.transforms import look_rotation, make_T

H_TRUE = np.array([[1.9, -0.3, 320.0], [0.12, 1.4, 80.0], [2e-4, 1.1e-3, 1.0]])


def random_ground(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform([-10, 2], [10, 30], (n, 2))


class TestSolve:
    def test_four_points_equal_getPerspectiveTransform(self):
        g = np.array([[0, 0], [4, 0.5], [4.2, 6], [-0.3, 5]], dtype=np.float64)
        p = apply_homography(H_TRUE, g).astype(np.float32).astype(np.float64)  # cv2 takes float32 points
        ref = cv2.getPerspectiveTransform(g.astype(np.float32), p.astype(np.float32))
        ours = solve_homography(g, p)
        assert np.abs(apply_homography(ours, g) - p).max() < 1e-9
        # cv2 5.x solves in single precision: agree to its precision on the whole quadrilateral
        grid = np.random.default_rng(0).uniform([0, 0], [4, 6], (200, 2))
        assert np.abs(apply_homography(ours, grid) - apply_homography(ref, grid)).max() < 5e-3

    def test_four_points_exact(self):
        g = random_ground(4, 3)
        p = apply_homography(H_TRUE, g)
        assert reprojection_rms(solve_homography(g, p), g, p) < 1e-9

    def test_least_squares_matches_findHomography(self):
        g = random_ground(60, 1)
        p = apply_homography(H_TRUE, g) + np.random.default_rng(5).normal(0, 0.7, (60, 2))
        ours = solve_homography(g, p)
        ref, _ = cv2.findHomography(g, p, 0)
        assert reprojection_rms(ours, g, p) <= reprojection_rms(ref, g, p) * (1 + 1e-6)
        np.testing.assert_allclose(apply_homography(ours, g), apply_homography(ref, g), atol=0.05)

    def test_linear_solution_without_refinement_is_close(self):
        g = random_ground(40, 2)
        p = apply_homography(H_TRUE, g) + np.random.default_rng(6).normal(0, 0.3, (40, 2))
        lin = solve_homography(g, p, refine=False)
        assert reprojection_rms(lin, g, p) < 0.5

    def test_noise_free_least_squares_is_exact(self):
        g = random_ground(25, 4)
        np.testing.assert_allclose(solve_homography(g, apply_homography(H_TRUE, g)), H_TRUE, rtol=1e-9, atol=1e-12)

    def test_degenerate_raises(self):
        g = np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]])
        with pytest.raises(CalibrationError, match="degenerate"):
            solve_homography(g, g)

    @pytest.mark.parametrize("g,p,msg", [
        (np.zeros((3, 2)), np.zeros((3, 2)), "at least 4"),
        (np.zeros((4, 3)), np.zeros((4, 2)), "shape"),
        (np.full((4, 2), np.nan), np.zeros((4, 2)), "NaN"),
    ])
    def test_bad_input(self, g, p, msg):
        with pytest.raises(CalibrationError, match=msg):
            solve_homography(g, p)

    def test_apply_inverse_round_trip(self):
        g = random_ground(10)
        np.testing.assert_allclose(apply_homography(np.linalg.inv(H_TRUE), apply_homography(H_TRUE, g)), g, atol=1e-9)


class TestPose:
    def test_recovers_exact_pose(self):
        T_ego_cam = make_T(look_rotation(0.3, np.deg2rad(35)), [1.0, 0.2, 1.1])
        T_cam_ego = np.linalg.inv(T_ego_cam)
        M = T_cam_ego[:3][:, [0, 1, 3]]  # ground (x, y, 1) -> camera, i.e. [r1 r2 t]
        g = np.random.default_rng(0).uniform([3, -3], [10, 5], (50, 2))
        T = pose_from_ground_homography(-2.5 * M, g)  # any scale and sign
        np.testing.assert_allclose(T, T_cam_ego, atol=1e-12)

    def test_refinement_reduces_error(self):
        T_cam_ego = np.linalg.inv(make_T(look_rotation(-0.2, np.deg2rad(40)), [0.0, 0.0, 1.0]))
        M = T_cam_ego[:3][:, [0, 1, 3]] @ np.diag([1.0, 1.0, 1.0])
        M_noisy = np.diag([1.01, 0.99, 1.0]) @ M  # an aspect error no rigid pose explains exactly
        g = np.random.default_rng(1).uniform([2, -3], [8, 3], (80, 2))
        T0 = pose_from_ground_homography(M_noisy, g)
        T1, rms = refine_pose_to_homography(T0, M_noisy, g)
        assert np.isfinite(rms) and rms < 0.05
        R = T1[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)


@pytest.mark.realdata
def test_real_chessboard_drone_pair(realdata):
    """dyfcalid: a drone top view and the undistorted back camera of the same chessboard."""
    from _geometry_realdata import realdata_set

    d = realdata_set(realdata, "dyfcalid_garage") / "extrinsic_calib_data"
    src = cv2.imread(str(d / "img_src_back.jpg"), cv2.IMREAD_GRAYSCALE)
    dst = cv2.imread(str(d / "img_dst_back.jpg"), cv2.IMREAD_GRAYSCALE)
    assert src is not None and dst is not None
    pts = {}
    for key, img in (("src", src), ("dst", dst)):
        for pattern in ((7, 6), (9, 6), (8, 6)):
            ok, c = cv2.findChessboardCorners(img, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH)
            if ok:
                c = cv2.cornerSubPix(img, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3))
                pts[key] = (pattern, c.reshape(-1, 2).astype(np.float64))
                break
    if "src" not in pts or "dst" not in pts or pts["src"][0] != pts["dst"][0]:
        pytest.fail(f"chessboard not found in both images: {[(k, v[0]) for k, v in pts.items()]}")
    top, cam = pts["dst"][1], pts["src"][1]
    # a 7x6 board is symmetric under a half turn: take the corner order the upstream H agrees with
    H_up = np.load(d.parent / "data" / "back" / "camera_back_H.npy")  # back camera -> drone top view
    top = min((top, top[::-1]), key=lambda t: np.abs(apply_homography(H_up, cam) - t).max())
    H = solve_homography(cam, top)  # camera image -> top view, the direction of the upstream H
    rms = reprojection_rms(H, cam, top)
    ref, _ = cv2.findHomography(cam, top, 0)
    assert rms < 1.5, f"real chessboard homography RMS {rms:.2f} px"
    assert rms <= reprojection_rms(ref, cam, top) + 1e-6
    # the upstream's own H (from its own clicks on the same pair) agrees on the board to a few px
    assert np.abs(apply_homography(H, cam) - apply_homography(H_up, cam)).max() < 3.0
    assert reprojection_rms(H_up, cam, top) < 2.0


def test_refine_fisheye_recovers_camera():
    from linemark.geometry.camera import FisheyeCamera
    from linemark.geometry.homography import refine_fisheye_to_pixels
    from linemark.geometry.synthetic_rig import synthetic_rig

    cam = synthetic_rig()["left"]
    true_model, T_true = cam.model, cam.T_cam_ego
    g = np.random.default_rng(3).uniform([-2, 1.5], [4, 6], (300, 2))
    target = true_model.project(np.c_[g, np.zeros(len(g))] @ T_true[:3, :3].T + T_true[:3, 3])
    start = FisheyeCamera(fx=true_model.fx * 1.03, fy=true_model.fy * 0.97, cx=true_model.cx + 4, cy=true_model.cy - 3,
                          k=true_model.k, image_size=true_model.image_size, max_theta_rad=true_model.max_theta_rad)
    T0 = make_T(look_rotation(0.02, 0.01) @ look_rotation(0, 0) .T @ T_true[:3, :3], T_true[:3, 3] + [0.03, -0.02, 0.01])
    model, T, rms = refine_fisheye_to_pixels(start, T0, g, target)
    assert rms < 1e-4
    np.testing.assert_allclose([model.fx, model.fy, model.cx, model.cy],
                               [true_model.fx, true_model.fy, true_model.cx, true_model.cy], atol=1e-3)
    np.testing.assert_allclose(T, T_true, atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=8, max_size=8), st.integers(4, 30))
def test_random_homographies_recovered(perturb, n):
    """Any well-conditioned homography is recovered from n >= 4 exact pairs."""
    H = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]) + np.r_[perturb, 0.0].reshape(3, 3) * [[1, 1, 100], [1, 1, 100],
                                                                                           [1e-3, 1e-3, 0]]
    g = np.random.default_rng(n).uniform(-5, 5, (n, 2))
    p = apply_homography(H, g)
    assume(np.all(np.isfinite(p)) and np.abs(g @ H[2, :2] + 1).min() > 0.2)
    est = solve_homography(g, p)
    np.testing.assert_allclose(apply_homography(est, g), p, atol=1e-6 * (1 + np.abs(p).max()))

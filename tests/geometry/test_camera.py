"""Camera models: agreement with cv2 and round trips over each model's whole field of view."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from linemark.errors import CalibrationError
from linemark.geometry.camera import FisheyeCamera, OcamCamera, PinholeCamera, camera_from_dict, in_image
from linemark.geometry.synthetic_rig import synthetic_rig

FISHEYE = synthetic_rig()["front"].model
PINHOLE = PinholeCamera(fx=800.0, fy=790.0, cx=640.3, cy=479.1, dist=(-0.28, 0.09, 1e-3, -5e-4, -0.012),
                        image_size=(1280, 960))
# the Front intrinsics of pjlab_ocam_garage (cam_K and world2cam polynomial), typed in
OCAM = OcamCamera(c=0.999838380441138, d=0.0004930391795583601, e=0.0002399186063006992,
                  cx=648.5992811830847, cy=481.3627675101494,
                  invpol=(627.927477776227, 466.028077028629, -2.8986629308847, 24.2220612718414, 72.6950631423446,
                          -33.3800489422008, -23.5185216191834, 114.225279210139, 139.347809599797,
                          61.1223487329993, 9.684055492906211), image_size=(1280, 960))
MODELS = {"fisheye": FISHEYE, "pinhole": PINHOLE, "ocam": OCAM}


def pixel_grid(model, step: int = 16) -> np.ndarray:
    w, h = model.image_size
    u, v = np.meshgrid(np.arange(0, w, step, dtype=float), np.arange(0, h, step, dtype=float))
    return np.stack([u.ravel(), v.ravel()], axis=1)


class TestAgainstCv2:
    def test_fisheye_matches_cv2(self):
        rng = np.random.default_rng(1)
        p = rng.uniform([-3, -3, 0.2], [3, 3, 5], (500, 3))
        ours = FISHEYE.project(p)
        ref, _ = cv2.fisheye.projectPoints(p[None], np.zeros(3), np.zeros(3), FISHEYE.K, FISHEYE.D)
        ok = np.isfinite(ours[:, 0])
        assert ok.mean() > 0.9
        np.testing.assert_allclose(ours[ok], ref[0][ok], atol=1e-9)

    def test_pinhole_matches_cv2(self):
        rng = np.random.default_rng(2)
        p = rng.uniform([-1, -0.8, 2], [1, 0.8, 4], (500, 3))
        ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), PINHOLE.K, np.array(PINHOLE.dist))
        np.testing.assert_allclose(PINHOLE.project(p), ref[:, 0], atol=1e-9)

    def test_fisheye_unproject_matches_cv2_undistort(self):
        px = pixel_grid(FISHEYE, 64)
        rays = FISHEYE.unproject(px)
        front = rays[:, 2] > 0.2  # cv2 undistortPoints works on z > 0 only
        und = cv2.fisheye.undistortPoints(px[front][None], FISHEYE.K, FISHEYE.D,
                                          criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))[0]
        np.testing.assert_allclose(rays[front, :2] / rays[front, 2:3], und, atol=1e-6)


class TestRoundTrips:
    @pytest.mark.parametrize("name", list(MODELS))
    def test_project_unproject_whole_image(self, name):
        """Every pixel of the image (4 px grid) inside the FOV comes back within 1e-6 px."""
        model = MODELS[name]
        px = pixel_grid(model, 4)
        rays = model.unproject(px)
        ok = np.isfinite(rays[:, 0])
        assert ok.mean() > 0.6, "FOV should cover most of the image"
        np.testing.assert_allclose(np.linalg.norm(rays[ok], axis=1), 1.0, atol=1e-12)
        back = model.project(rays[ok])
        assert np.abs(back - px[ok]).max() < 1e-6

    @pytest.mark.parametrize("name", list(MODELS))
    @settings(max_examples=60, deadline=None)
    @given(data=st.data())
    def test_unproject_project_property(self, name, data):
        model = MODELS[name]
        w, h = model.image_size
        u = data.draw(st.floats(-0.5, w - 0.5))
        v = data.draw(st.floats(-0.5, h - 0.5))
        ray = model.unproject(np.array([[u, v]]))
        if not np.isfinite(ray).all():
            return  # outside this model's FOV (image corners of a fisheye)
        np.testing.assert_allclose(model.project(ray)[0], [u, v], atol=1e-6)

    @settings(max_examples=60, deadline=None)
    @given(theta=st.floats(0.0, np.deg2rad(97.0)), phi=st.floats(-np.pi, np.pi), r=st.floats(0.1, 50.0))
    def test_fisheye_beyond_90_degrees(self, theta, phi, r):
        p = r * np.array([[np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]])
        px = FISHEYE.project(p)
        np.testing.assert_allclose(FISHEYE.unproject(px), p / r, atol=1e-9)


class TestValidation:
    def test_fisheye_bad_K_shape(self):
        with pytest.raises(CalibrationError, match="field 'K'"):
            FisheyeCamera.from_K_D(np.eye(2), np.zeros(4), (640, 480), name="front")

    def test_nan_distortion(self):
        with pytest.raises(CalibrationError, match="'D' contains NaN"):
            FisheyeCamera.from_K_D(np.eye(3), [0, np.nan, 0, 0], (640, 480))

    def test_dict_round_trip_and_errors(self):
        for model in MODELS.values():
            again = camera_from_dict(model.to_dict())
            px = pixel_grid(model, 97)
            np.testing.assert_allclose(again.project(model.unproject(px)), model.project(model.unproject(px)))
        with pytest.raises(CalibrationError, match="model.type"):
            camera_from_dict({"type": "nope"}, source="x.json")
        with pytest.raises(CalibrationError, match="x.json.*missing field 'model.fx'"):
            camera_from_dict({"type": "opencv_fisheye", "image_size": [10, 10]}, source="x.json")

    def test_in_image(self):
        px = np.array([[0, 0], [-0.6, 0], [1279.4, 959.4], [np.nan, 3]])
        assert in_image(px, (1280, 960)).tolist() == [True, False, True, False]

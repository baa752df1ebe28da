"""IPM: pixel -> ground -> pixel for every camera model, over the whole image."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_camera import OCAM, PINHOLE, pixel_grid

from linemark.geometry.ipm import ground_to_pixel, pixel_to_ground
from linemark.geometry.rig import CameraName, RigCamera
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.geometry.transforms import look_rotation, make_T

RIG = synthetic_rig()
T_SIDE = make_T(look_rotation(np.pi / 2, np.deg2rad(55.0)), [0.9, 1.0, 1.05])
CAMS = {
    "fisheye_front": RIG["front"],
    "fisheye_left": RIG["left"],
    "pinhole": RigCamera(CameraName.FRONT, PINHOLE, make_T(look_rotation(0.0, np.deg2rad(30.0)), [2.0, 0.0, 1.2])),
    "ocam": RigCamera(CameraName.LEFT, OCAM, T_SIDE),
}


@pytest.mark.parametrize("name", list(CAMS))
def test_pixel_ground_pixel_whole_image(name):
    cam = CAMS[name]
    px = pixel_grid(cam.model, 4)
    ground = pixel_to_ground(cam, px)
    hit = np.isfinite(ground[:, 0])
    assert hit.mean() > 0.3, "a downward-looking camera sees the ground in much of its image"
    assert np.all(ground[hit, 2] == 0.0)
    back = ground_to_pixel(cam, ground[hit])
    err = np.abs(back - px[hit]).max()
    assert err < 1e-6, f"{name}: round trip error {err:.2e} px"


@pytest.mark.parametrize("name", list(CAMS))
def test_sky_pixels_are_nan(name):
    cam = CAMS[name]
    px = pixel_grid(cam.model, 8)
    rays_ego = cam.rays_in_ego(px)[1]
    up = rays_ego[:, 2] > 1e-3
    assert up.any()
    assert np.isnan(pixel_to_ground(cam, px[up])).all()


@settings(max_examples=80, deadline=None)
@given(x=st.floats(-12, 12), y=st.floats(-12, 12))
def test_ground_pixel_ground_property(x, y):
    """A ground point any fisheye of the rig sees comes back to itself (1e-9 m)."""
    p = np.array([[x, y, 0.0]])
    for cam in RIG:
        px = ground_to_pixel(cam, p)
        if not np.isfinite(px).all():
            continue
        w, h = cam.image_size
        if not (-0.5 <= px[0, 0] < w - 0.5 and -0.5 <= px[0, 1] < h - 0.5):
            continue
        np.testing.assert_allclose(pixel_to_ground(cam, px), p, atol=1e-9)


def test_known_geometry():
    """A camera 1 m up looking straight down sees the point below its centre pixel."""
    from linemark.geometry.camera import PinholeCamera

    model = PinholeCamera(fx=500.0, fy=500.0, cx=319.5, cy=239.5, dist=(0, 0, 0, 0, 0), image_size=(640, 480))
    R = look_rotation(0.0, np.pi / 2)  # looking down, image up = ego forward
    cam = RigCamera(CameraName.FRONT, model, make_T(R, [3.0, 1.0, 1.0]))
    g = pixel_to_ground(cam, np.array([[319.5, 239.5], [319.5, 239.5 - 50.0]]))
    np.testing.assert_allclose(g, [[3.0, 1.0, 0.0], [3.1, 1.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(ground_to_pixel(cam, np.array([[3.1, 1.0]])), [[319.5, 189.5]], atol=1e-9)

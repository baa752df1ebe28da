"""Renderer building blocks: fast unprojection, clamped projection, LUT round trip, atlas windows."""

from __future__ import annotations

import cv2
import numpy as np

from linemark.data.ground import Raster, fill_convex_aa, stroke_quad
from linemark.data.render import (
    GROUND_LEVELS,
    AtlasSpec,
    build_atlas,
    build_lut,
    project_clamped,
    unproject_fast,
)
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.geometry.transforms import inv_T, se2_to_T


def test_unproject_fast_equals_the_camera_model():
    cam = synthetic_rig((640, 480))["left"].model
    px = np.random.default_rng(0).uniform([-20, -20], [660, 500], (20000, 2))
    a, b = unproject_fast(cam, px), cam.unproject(px)
    ok = np.isfinite(b).all(axis=1)
    assert (np.isfinite(a).all(axis=1) == ok).all()
    assert np.abs(a[ok] - b[ok]).max() < 1e-12


def test_project_clamped_matches_inside_and_clamps_outside_the_fov():
    cam = synthetic_rig((640, 480))["front"].model
    rng = np.random.default_rng(1)
    p = rng.normal(size=(5000, 3))
    ref = cam.project(p)
    got = project_clamped(cam, p)
    ok = np.isfinite(ref).all(axis=1)
    np.testing.assert_allclose(got[ok], ref[ok], atol=1e-9)
    assert np.isfinite(got).all()
    r_max = np.linalg.norm(got - [cam.cx, cam.cy], axis=1).max()
    assert r_max < 1.05 * np.linalg.norm(ref[ok] - [cam.cx, cam.cy], axis=1).max()


def test_lut_floor_points_project_back_to_their_pixels():
    rig = synthetic_rig((320, 240))
    spec = AtlasSpec(256, tuple(0.02 * 2 ** k for k in range(GROUND_LEVELS)), (0.05, 0.1, 0.2))
    for cam in rig:
        lut = build_lut(cam, spec, 2.9, (0.8, 0.8, 0.8), "day")
        assert lut.floor_mask.sum() > 0.2 * lut.valid.sum() and len(lut.ego_idx) > 0
        v, u = np.nonzero(lut.floor_mask)
        pick = np.random.default_rng(2).choice(len(u), 300, replace=False)
        px = np.stack([u[pick], v[pick]], 1).astype(float)
        o, d = cam.rays_in_ego(px)
        ground = o + d * (-o[2] / d[:, 2])[:, None]
        np.testing.assert_allclose(cam.project_ego(ground), px, atol=1e-6)
        assert not (lut.floor_mask & ~lut.valid).any()


def test_atlas_windows_hold_the_world_at_the_ego_pose():
    m = 0.02
    img = np.zeros((800, 800, 3), np.uint8)
    origin = (-3.0, -3.0)
    dot = np.array([5.0, 3.0])
    c = np.zeros((800, 800), np.float32)
    fill_convex_aa(c, (stroke_quad(dot - [0.06, 0], dot + [0.06, 0], 0.12) - origin) / m, 1.0)
    img[..., 0] = (c * 255).astype(np.uint8)
    levels = [img]
    for _ in range(GROUND_LEVELS - 1):
        levels.append(cv2.pyrDown(levels[-1]))
    spec = AtlasSpec(256, tuple(m * 2 ** k for k in range(GROUND_LEVELS)), (0.05,))
    T = se2_to_T(4.1, 2.3, 0.4)
    atlas = build_atlas(spec, Raster(levels, m, origin), Raster([img], 0.05, origin), T)
    pe = inv_T(T)[:2, :2] @ dot + inv_T(T)[:2, 3]
    for k in range(4):
        want = spec.to_atlas(pe[None], k)[0]
        win = atlas[k * 256 : (k + 1) * 256, :, 0].astype(float)
        vv, uu = np.mgrid[0:256, 0:256]
        got = np.array([(win * uu).sum() / win.sum(), (win * vv).sum() / win.sum() + k * 256])
        np.testing.assert_allclose(got, want, atol=0.05)


def test_antialiased_paint_is_centred_and_has_the_right_area():
    rows = np.arange(60)
    for y in (30.0, 30.25, 30.5, 30.8):
        c = np.zeros((60, 60), np.float32)
        fill_convex_aa(c, stroke_quad(np.array([10.0, y]), np.array([50.0, y]), 7.5), 1.0)
        col = c[:, 30]
        assert abs((col * rows).sum() / col.sum() - y) < 0.02 and abs(col.sum() - 7.5) < 1e-5

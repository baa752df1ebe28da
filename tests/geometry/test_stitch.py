"""Stitcher: LUT weights, both directions of the tables, and a stitch of a known ground texture."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from linemark.errors import ImageError
from linemark.geometry.bev import BevSpec
from linemark.geometry.ipm import ground_to_pixel, pixel_to_ground
from linemark.geometry.rig import CAMERA_ORDER, CameraName
from linemark.geometry.stitch import StitchConfig, Stitcher, blend_weights
from linemark.geometry.synthetic_rig import synthetic_rig

SIZE = (640, 480)
RIG = synthetic_rig(SIZE)


def texture(points_in_ego: np.ndarray) -> np.ndarray:
    """A smooth RGB ground texture (N, 3) float in 0..255, plus a 30 cm white stripe at y = 2.4 m."""
    x, y = points_in_ego[:, 0], points_in_ego[:, 1]
    rgb = np.stack([128 + 70 * np.sin(0.9 * x + 0.3), 128 + 70 * np.cos(0.7 * y), 128 + 50 * np.sin(0.5 * (x + y))], 1)
    stripe = 1.0 / (1.0 + np.exp(np.clip((np.abs(y - 2.4) - 0.15) / 0.03, -50, 50)))
    return rgb * (1 - stripe[:, None]) + 250 * stripe[:, None]


def render(rig) -> list[np.ndarray]:
    """Each camera's image of the textured ground plane (above-horizon pixels: grey)."""
    out = []
    for cam in rig:
        w, h = cam.image_size
        v, u = np.mgrid[0:h, 0:w]
        g = pixel_to_ground(cam, np.stack([u.ravel(), v.ravel()], 1).astype(float))
        col = np.where(np.isfinite(g[:, :1]), texture(np.nan_to_num(g)), 90.0)
        out.append(np.clip(np.rint(col), 0, 255).astype(np.uint8).reshape(h, w, 3))
    return out


@pytest.fixture(scope="module")
def stitcher() -> Stitcher:
    return Stitcher(RIG, BevSpec())


@functools.lru_cache(maxsize=1)
def rendered_frames() -> tuple[np.ndarray, ...]:
    """The synthetic rig's four frames, rendered once per test session."""
    return tuple(render(RIG))


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    return list(rendered_frames())


class TestTables:
    def test_weights_partition_of_unity(self, stitcher):
        w = stitcher.weights
        assert w.shape == (4, 600, 480) and w.dtype == np.float32
        total = w.sum(axis=0)
        seen = stitcher.valid_masks.any(axis=0)
        np.testing.assert_allclose(total[seen], 1.0, atol=1e-6)
        assert np.all(total[~seen] == 0)
        assert (w > 0).sum(axis=0).max() == 2, "at most two cameras blend at a pixel"
        assert np.all(stitcher.valid_masks | (w == 0))
        assert seen.mean() > 0.9

    def test_ego_footprint_masked(self, stitcher):
        foot = stitcher.spec.footprint_mask(RIG.footprint)
        assert foot.sum() > 1000
        assert not stitcher.valid_masks[:, foot].any()

    def test_weights_change_smoothly(self, stitcher):
        """No hard seams: where the set of valid cameras does not change, neighbour weights differ little."""
        w, m = stitcher.weights, stitcher.valid_masks
        for axis in (1, 2):
            dw = np.abs(np.diff(w, axis=axis)).max(axis=0)
            same = np.all(np.diff(m.astype(np.int8), axis=axis) == 0, axis=0)
            assert dw[same].max() < 0.15

    def test_sector_assignment(self, stitcher):
        spec = stitcher.spec
        px = spec.ego_to_bev_px(np.array([[6.0, 0.0], [-6.0, 0.0], [0.0, 5.0], [0.0, -5.0]]))
        cam, _ = stitcher.bev_to_camera(px)
        assert cam.tolist() == [0, 1, 2, 3]

    def test_bev_camera_round_trip(self, stitcher):
        rng = np.random.default_rng(0)
        bev = rng.uniform([0, 0], [479, 599], (2000, 2))
        cam, px = stitcher.bev_to_camera(bev)
        seen = cam >= 0
        assert seen.mean() > 0.85
        assert np.isnan(px[~seen]).all()
        for c in range(4):
            sel = cam == c
            np.testing.assert_allclose(stitcher.camera_to_bev(CAMERA_ORDER[c], px[sel]), bev[sel], atol=1e-6)

    def test_outside_and_footprint_have_no_camera(self, stitcher):
        centre = [[stitcher.spec.ego_u, stitcher.spec.ego_v]]
        cam, px = stitcher.bev_to_camera(np.array(centre + [[-5.0, 3.0], [480.0, 10.0]]))
        assert cam.tolist() == [-1, -1, -1] and np.isnan(px).all()

    def test_maps_for_are_the_projections(self, stitcher):
        mx, my = stitcher.maps_for(CameraName.LEFT)
        valid = stitcher.valid_masks[2]
        grid = stitcher.spec.pixel_grid_ego()[valid]
        expect = ground_to_pixel(RIG["left"], grid)
        np.testing.assert_allclose(np.stack([mx[valid], my[valid]], 1), expect, atol=1e-3)  # float32
        assert np.all(mx[~valid] < 0)

    def test_blend_weights_pure(self):
        valid = np.array([[True, True, False], [True, True, True], [False, False, True], [False, False, False]])
        scores = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 5.0], [0.0, 0.0, 4.9], [0.0, 0.0, 0.0]])
        w = blend_weights(valid, scores, band_m=0.5)
        np.testing.assert_allclose(w[:, 0], [1, 0, 0, 0])
        np.testing.assert_allclose(w[:, 1], [0.5, 0.5, 0, 0])
        assert w[1, 2] > w[2, 2] > 0 and w[0, 2] == 0  # camera 0 is third best: dropped


class TestStitch:
    def test_matches_ground_texture(self, stitcher, frames):
        """The BEV of a rendered ground texture is that texture: no ghosting, no seams, in every region."""
        bev = stitcher.stitch(frames)
        assert bev.shape == (600, 480, 3) and bev.dtype == np.uint8
        seen = stitcher.coverage
        expect = texture(stitcher.spec.pixel_grid_ego().reshape(-1, 3)).reshape(600, 480, 3)
        err = np.abs(bev.astype(float) - expect)[seen]
        assert np.percentile(err, 99) < 6.0 and err.mean() < 1.5
        seam = (stitcher.weights > 0).sum(axis=0) == 2
        assert np.abs(bev.astype(float) - expect)[seam].mean() < 1.5
        assert np.all(bev[~seen] == 0)

    def test_fast_path_equals_reference(self, stitcher, frames):
        fast = stitcher.stitch(frames).astype(int)
        ref = stitcher.stitch_reference(frames).astype(int)
        assert np.abs(fast - ref).max() <= 2

    def test_dict_input_and_out_buffer(self, stitcher, frames):
        a = stitcher.stitch(frames)
        buf = np.full((600, 480, 3), 7, np.uint8)
        b = stitcher.stitch({c.value: f for c, f in zip(CAMERA_ORDER, frames, strict=True)}, out=buf)
        assert b is buf
        np.testing.assert_array_equal(a, b)

    def test_other_bev_size(self, frames):
        spec = BevSpec(300, 200, 0.06)
        st = Stitcher(RIG, spec, StitchConfig(band_m=0.3))
        assert st.stitch(frames).shape == (300, 200, 3)

    def test_wrong_size_names_camera(self, stitcher, frames):
        bad = list(frames)
        bad[1] = np.zeros((100, 120, 3), np.uint8)
        with pytest.raises(ImageError, match="image 'rear': size is 120x100, the rig expects 640x480"):
            stitcher.stitch(bad)

    @pytest.mark.parametrize("bad,msg", [
        ("three", "expected 4 images"),
        ("missing", "missing camera.*right"),
        ("gray", "expected RGB uint8"),
        ("float", "expected RGB uint8"),
        ("unknown", "unknown camera 'top'"),
    ])
    def test_bad_images(self, stitcher, frames, bad, msg):
        named = dict(zip(CAMERA_ORDER, frames, strict=True))
        arg = {
            "three": frames[:3],
            "missing": {k: v for k, v in named.items() if k != CameraName.RIGHT},
            "gray": [f[:, :, 0] for f in frames],
            "float": [f.astype(np.float32) for f in frames],
            "unknown": {**{k.value: v for k, v in named.items()}, "top": frames[0]},
        }[bad]
        with pytest.raises(ImageError, match=msg):
            stitcher.stitch(arg)


def test_rig_that_sees_nothing_is_an_error():
    from linemark.errors import CalibrationError
    from linemark.geometry.rig import EgoFootprint, Rig, RigCamera
    from linemark.geometry.transforms import look_rotation, make_T

    # cameras looking straight up never see the ground within a few metres
    up = {n: RigCamera(n, RIG[n].model, make_T(look_rotation(0.0, -np.pi / 2), [0, 0, 1.0])) for n in CAMERA_ORDER}
    with pytest.raises(CalibrationError, match="no camera sees any pixel"):
        Stitcher(Rig(up, name="sky", footprint=EgoFootprint(0.1, 0.1)), BevSpec(20, 20, 0.1))


def test_bad_config():
    from linemark.errors import ConfigError

    with pytest.raises(ConfigError, match="band_m"):
        StitchConfig(band_m=0.0)


def test_workers_and_nearest(stitcher, frames):
    two = Stitcher(RIG, BevSpec(), StitchConfig(workers=2))
    np.testing.assert_array_equal(two.stitch(frames), stitcher.stitch(frames))
    near = Stitcher(RIG, BevSpec(), StitchConfig(interpolation="nearest")).stitch(frames).astype(int)
    assert np.abs(near - stitcher.stitch(frames).astype(int)).mean() < 3.0


def test_maps_for_feature_resolution(stitcher):
    """Maps for a feature map of a quarter the image size sample what the scaled camera sees."""
    mx, my = stitcher.maps_for("front", source_size=(160, 120))
    small = RIG.scaled((160, 120))["front"]
    valid = stitcher.valid_masks[0]
    expect = ground_to_pixel(small, stitcher.spec.pixel_grid_ego()[valid])
    np.testing.assert_allclose(np.stack([mx[valid], my[valid]], 1), expect, atol=1e-3)


def test_workers_never_race(frames):
    """Many threaded stitches equal the single-threaded one (BORDER_TRANSPARENT rewrites skipped pixels,
    so workers must own disjoint rows)."""
    rng = np.random.default_rng(1)
    noisy = [rng.integers(1, 255, f.shape, dtype=np.uint8) for f in frames]
    ref = Stitcher(RIG, BevSpec(), StitchConfig(workers=1)).stitch(noisy)
    st = Stitcher(RIG, BevSpec(), StitchConfig(workers=4, band_rows=8))
    for _ in range(40):
        np.testing.assert_array_equal(st.stitch(noisy), ref)

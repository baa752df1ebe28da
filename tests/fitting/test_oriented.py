"""Orientation-robust Algorithm 1 (linemark/fitting/oriented.py)."""

import numpy as np
import pytest
from _fitting_masks import line_mask

from linemark.fitting.config import FittingConfig
from linemark.fitting.oriented import component_axes, fit_oriented, group_by_angle
from linemark.fitting.scanline import fit_scanlines
from linemark.landmarks import LandmarkType

SHAPE = (600, 480)
LANE = LandmarkType.LANE


def _axis_deg(ln):
    return np.rad2deg(np.mod(np.arctan2(ln.direction_px[1], ln.direction_px[0]), np.pi))


def test_component_axes_angle():
    m = line_mask(SHAPE, [((150, 300), (400, 300)), ((100, 50), (100, 550))])
    _, ids, ang, elong, area = component_axes(m, 10)
    assert len(ids) == 2
    assert sorted(np.rad2deg(ang).round()) == [0, 90]
    assert np.all(elong > 10)


def test_groups_split_perpendicular_components():
    ang = np.deg2rad(np.array([0.0, 2.0, 90.0, 178.0]))
    groups = group_by_angle(ang, np.full(4, 50.0), np.full(4, 100.0), np.deg2rad(20))
    members = sorted(sorted(g.tolist()) for g, _ in groups)
    assert members == [[0, 1, 3], [2]]        # 178 deg is 2 deg from 0 (angles are mod 180)


def test_perpendicular_lines_fail_paper_but_work_oriented():
    m = line_mask(SHAPE, [((0, 200), (479, 200)), ((0, 420), (479, 430))])
    assert fit_scanlines(m, LANE, FittingConfig()).lines == []
    lines = fit_oriented(m, LANE, FittingConfig())
    assert len(lines) == 2
    for ln in lines:
        assert min(_axis_deg(ln), 180 - _axis_deg(ln)) < 1.5     # horizontal in BEV
    vs = sorted(ln.point_px[1] + (240 - ln.point_px[0]) * ln.direction_px[1] / ln.direction_px[0] for ln in lines)
    assert vs[0] == pytest.approx(200, abs=0.8) and vs[1] == pytest.approx(425, abs=0.8)
    assert all(ln.length_px > 450 for ln in lines)


def test_steep_lines_identical_to_paper():
    m = line_mask(SHAPE, [((100, 0), (130, 599)), ((300, 0), (300, 599))])
    a = fit_scanlines(m, LANE, FittingConfig()).lines
    b = fit_oriented(m, LANE, FittingConfig())
    assert len(a) == len(b) == 2
    for x, y in zip(a, b, strict=True):
        assert np.allclose(x.point_px, y.point_px) and np.allclose(x.direction_px, y.direction_px)


def test_mixed_orientations_are_fitted_separately():
    m = line_mask(SHAPE, [((100, 0), (100, 599)), ((150, 300), (479, 300))])
    lines = fit_oriented(m, LANE, FittingConfig())
    axes = sorted(min(_axis_deg(ln), 180 - _axis_deg(ln)) for ln in lines)
    assert len(lines) == 2 and axes[0] < 1 and axes[1] > 89


def test_second_pass_recovers_line_with_minority_count():
    m = line_mask(SHAPE, [((100, 0), (100, 599)), ((300, 0), (300, 150))])
    assert len(fit_scanlines(m, LANE, FittingConfig()).lines) == 1
    lines = fit_oriented(m, LANE, FittingConfig())
    us = sorted(ln.point_px[0] for ln in lines)
    assert len(lines) == 2 and us[0] == pytest.approx(100, abs=0.5) and us[1] == pytest.approx(300, abs=0.5)


def test_single_pass_config_matches_paper_count():
    m = line_mask(SHAPE, [((100, 0), (100, 599)), ((300, 0), (300, 150))])
    assert len(fit_oriented(m, LANE, FittingConfig(max_passes=1))) == 1


def test_noise_blobs_only():
    rng = np.random.default_rng(0)
    m = np.zeros(SHAPE, bool)
    m[rng.integers(0, 600, 40), rng.integers(0, 480, 40)] = True
    assert fit_oriented(m, LANE, FittingConfig()) == []


def test_oblique_dashed_lines_are_fitted_per_collinear_cluster():
    # two parallel dashed lanes 16 deg off the heading, dashes staggered so that most scan lines cross only
    # one of them (the ego turning): Algorithm 1's count consistency fails on the whole mask; the fit of
    # collinear clusters finds both lines (held-out default_b, GT perception: lane MD 9.8 % -> 0.0 %)
    a = np.deg2rad(106.0)                              # direction in (u, v) from +u
    d = np.array([np.cos(a), np.sin(a)])
    segs = []
    for base, phase in (((120.0, 330.0), 0.0), ((300.0, 390.0), 55.0)):
        for k in range(3):
            s0 = phase + k * 200.0
            p0, p1 = np.array(base) + d * s0, np.array(base) + d * (s0 + 100.0)
            segs.append((tuple(p0), tuple(p1)))
    m = line_mask(SHAPE, segs, width=5)
    lines = fit_oriented(m, LANE, FittingConfig())
    assert len(lines) == 2
    for ln in lines:
        assert abs(_axis_deg(ln) - 106.0) < 1.5
    def cross(a, b):          # the 2-D cross product (numpy 2 deprecates np.cross of 2-vectors)
        return float(a[0] * b[1] - a[1] * b[0])

    offs = sorted(cross(d, ln.point_px) for ln in lines)
    want = sorted(cross(d, b) for b in ((120.0, 330.0), (300.0, 390.0)))
    np.testing.assert_allclose(offs, want, atol=2.0)

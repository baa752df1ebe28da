"""Longitudinal parking lines (linemark/fitting/parking.py)."""

import numpy as np
import pytest
from _fitting_masks import line_mask

from linemark.fitting.config import FittingConfig
from linemark.fitting.parking import fit_parking
from linemark.fitting.scanline import fit_scanlines
from linemark.landmarks import LandmarkType

SHAPE = (600, 480)
M = 0.03


def _slot_row(u_line, tilt_px=0, side=-1):
    """A longitudinal line at column u_line (tilted by tilt_px over the image) with dividers every 83 px."""
    segs = [((u_line, 0), (u_line + tilt_px, 599))]
    for v in range(20, 600, 83):
        u = u_line + tilt_px * v / 599
        segs.append(((u, v), (u + side * 160, v)))
    return segs


def test_dividers_disturb_scanlines_but_not_longitudinal_traversal():
    m = line_mask(SHAPE, _slot_row(200))
    paper = fit_scanlines(m, LandmarkType.PARKING, FittingConfig()).lines
    lines = fit_parking(m, FittingConfig(), M)
    assert len(lines) == 1
    assert abs(lines[0].direction_px[0]) < 1e-3
    assert lines[0].point_px[0] == pytest.approx(200, abs=0.5)
    assert lines[0].length_px > 550
    assert len(paper) == 1     # paper's scan lines still see it, but the dividers removed rows


def test_tilted_aisle_uses_lane_angle():
    tilt = 60
    m = line_mask(SHAPE, _slot_row(150, tilt) + [((400, 0), (400 + tilt, 599))])
    heading = np.arctan2(-tilt, -599) + np.pi     # ego heading of the BEV direction (tilt, 599)
    heading = (heading + np.pi / 2) % np.pi - np.pi / 2
    lines = fit_parking(m, FittingConfig(), M, heading_rad=heading)
    assert len(lines) == 2
    for ln in lines:
        assert ln.direction_px[0] / ln.direction_px[1] == pytest.approx(tilt / 599, abs=2e-3)


def test_wrong_initial_angle_is_refined():
    tilt = 40
    m = line_mask(SHAPE, _slot_row(200, tilt))
    lines = fit_parking(m, FittingConfig(), M, heading_rad=0.0)
    assert len(lines) == 1
    assert lines[0].direction_px[0] / lines[0].direction_px[1] == pytest.approx(tilt / 599, abs=2e-3)


def test_two_longitudinal_lines_both_sides():
    m = line_mask(SHAPE, _slot_row(150, side=-1) + _slot_row(330, side=1))
    lines = fit_parking(m, FittingConfig(), M)
    assert sorted(round(ln.point_px[0]) for ln in lines) == [150, 330]


def test_dividers_only_give_nothing():
    m = line_mask(SHAPE, [((0, v), (150, v)) for v in range(20, 600, 83)])
    assert fit_parking(m, FittingConfig(), M) == []


def test_empty():
    assert fit_parking(np.zeros(SHAPE, bool), FittingConfig(), M) == []

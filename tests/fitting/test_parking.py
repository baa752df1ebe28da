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


def _u_at(line, v):
    """Column of a fitted line at row v."""
    p, d = line.point_px, line.direction_px
    return p[0] + (v - p[1]) * d[0] / d[1]


@pytest.mark.parametrize("side", ["right", "left"])
def test_line_cut_by_the_border_keeps_its_centre(side):
    """A 6-px line whose centre runs 2 px inside the BEV's side border has only 5 of its 6 px of paint in
    the image on every row: the centre of what is visible lies 0.5-2.5 px inside the true one. With a
    whole line elsewhere in the frame (its paint width, 6 px, is the reference), the fit puts the cut rows'
    centres half that width from their inner edge."""
    w = SHAPE[1]
    u_cut = w - 1 - 2.0 if side == "right" else 2.0
    m = line_mask(SHAPE, [((u_cut, 0), (u_cut, 599)), ((240, 0), (240, 599))], width=6)
    lines = sorted(fit_parking(m, FittingConfig(), M), key=lambda ln: ln.point_px[0])
    assert len(lines) == 2
    cut = lines[1] if side == "right" else lines[0]
    # the centre of the true paint (6 px wide, so columns u_cut - 2.5 .. u_cut + 2.5 as rasterised)
    true_centre = float(np.mean(np.flatnonzero(line_mask(SHAPE + np.array([0, 20]), [((u_cut + 10, 0),
                                                                                     (u_cut + 10, 599))], width=6)[300])) - 10)
    assert _u_at(cut, 300) == pytest.approx(true_centre, abs=0.3)
    visible = float(np.mean(np.flatnonzero(m[300] & (np.abs(np.arange(w) - u_cut) < 5))))
    assert abs(visible - true_centre) > 0.4          # the visible paint alone is off (the case is real)


def test_line_leaving_through_the_border_uses_its_whole_rows():
    """A tilted line that leaves the BEV sideways half-way down: its cut rows are left out of the fit."""
    w = SHAPE[1]
    m = line_mask(SHAPE, [((w - 30, 0), (w + 10, 599))], width=6)
    lines = fit_parking(m, FittingConfig(), M, heading_rad=np.arctan2(40, 599))
    assert len(lines) == 1
    for v in (50, 200):
        assert _u_at(lines[0], v) == pytest.approx(w - 30 + 40 * v / 599, abs=0.5)


def test_aisle_across_the_bev_is_not_border_corrected():
    """Lines across the BEV (aisle at 90 deg): the side borders run along the rotated rows; the fit is the
    plain one."""
    m = line_mask(SHAPE, [((0, 200), (479, 200)), ((100, 400), (400, 400))], width=6)
    lines = sorted(fit_parking(m, FittingConfig(), M, heading_rad=np.pi / 2), key=lambda ln: ln.point_px[1])
    assert len(lines) == 2
    assert [ln.point_px[1] for ln in lines] == pytest.approx([200, 400], abs=0.6)


@pytest.mark.parametrize("row_step", [1, 2, 3, 4])
def test_warp_rows_is_every_kth_row_of_the_warp(row_step):
    """``_warp_rows`` = the rows 0, k, 2k, ... of the full nearest-neighbour warp, pixel for pixel."""
    import cv2

    from linemark.fitting.oriented import rotation_to_vertical
    from linemark.fitting.parking import _warp_rows

    rng = np.random.default_rng(3)
    src = (rng.random((157, 211)) < 0.3).astype(np.uint8)
    for deg in (0.7, 3.0, 31.0, 89.2, 121.5):
        R, o, (side, _) = rotation_to_vertical(np.deg2rad(deg), src.shape)
        M = np.hstack([R, o[:, None]])
        for width, height in ((side, side), (side - 17, side - 40)):
            full = cv2.warpAffine(src, M, (width, height), flags=cv2.INTER_NEAREST)
            np.testing.assert_array_equal(_warp_rows(src, M, width, height, row_step), full[::row_step])

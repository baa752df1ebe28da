"""Algorithm 1 (linemark/fitting/scanline.py): every step on hand-made masks."""

import numpy as np
import pytest
from _fitting_masks import line_mask

from linemark.fitting.config import FittingConfig
from linemark.fitting.scanline import fit_scanlines, most_frequent_count, scan_runs
from linemark.landmarks import LandmarkType

SHAPE = (600, 480)
LANE = LandmarkType.LANE


class TestScanRuns:
    def test_two_intersections_per_run_at_run_edges(self):
        m = np.zeros((8, 20), bool)
        m[:, 3:6] = True
        m[:, 10:11] = True
        runs = scan_runs(m, interval_px=4)
        assert runs.rows.tolist() == [2, 6]
        assert runs.counts.tolist() == [4, 4]
        assert runs.start_u.tolist() == [3, 10, 3, 10]
        assert runs.end_u.tolist() == [5, 10, 5, 10]

    def test_runs_touching_the_image_border(self):
        m = np.zeros((4, 10), bool)
        m[:, :2] = True
        m[:, 8:] = True
        runs = scan_runs(m, 4)
        assert runs.start_u.tolist() == [0, 8] and runs.end_u.tolist() == [1, 9]

    def test_min_run_filters_speckles(self):
        m = np.zeros((4, 10), bool)
        m[2, 4] = True
        assert scan_runs(m, 4, min_run_px=1).counts.tolist() == [2]
        assert scan_runs(m, 4, min_run_px=2).counts.tolist() == [0]

    def test_equal_intervals(self):
        runs = scan_runs(np.zeros((100, 10), bool), 7)
        assert np.all(np.diff(runs.rows) == 7)


class TestMostFrequentCount:
    def test_mode_ignores_rows_without_intersections(self):
        assert most_frequent_count(np.array([0, 0, 0, 0, 2, 2, 4])) == 2

    def test_tie_goes_to_more_lines(self):
        assert most_frequent_count(np.array([2, 2, 4, 4, 6])) == 4

    def test_empty(self):
        assert most_frequent_count(np.array([0, 0])) == 0


class TestFitScanlines:
    def test_single_vertical_line(self):
        m = line_mask(SHAPE, [((100, 0), (100, 599))])
        fit = fit_scanlines(m, LANE, FittingConfig())
        assert fit.c_star == 2 and len(fit.lines) == 1
        ln = fit.lines[0]
        assert abs(ln.direction_px[0]) < 1e-9
        assert ln.point_px[0] == pytest.approx(100.0)
        assert ln.length_px == pytest.approx(596, abs=8)

    def test_tilted_line_slope_is_recovered(self):
        m = line_mask(SHAPE, [((100, 0), (160, 599))])
        ln = fit_scanlines(m, LANE, FittingConfig()).lines[0]
        slope = ln.direction_px[0] / ln.direction_px[1]      # du/dv
        assert slope == pytest.approx(60 / 599, abs=2e-3)

    def test_c_star_over_two_lines_in_order(self):
        m = line_mask(SHAPE, [((100, 0), (100, 599)), ((300, 0), (320, 599)), ((400, 0), (400, 599))])
        fit = fit_scanlines(m, LANE, FittingConfig())
        assert fit.c_star == 6
        us = [ln.point_px[0] + (300 - ln.point_px[1]) * ln.direction_px[0] / ln.direction_px[1] for ln in fit.lines]
        assert us == sorted(us) and len(us) == 3
        assert us[0] == pytest.approx(100, abs=0.5) and us[2] == pytest.approx(400, abs=0.5)

    def test_rows_with_other_counts_are_abandoned(self):
        # a blob on a few rows adds intersections there: those scan lines must not disturb the fit
        m = line_mask(SHAPE, [((100, 0), (100, 599))])
        m[200:230, 300:310] = True
        fit = fit_scanlines(m, LANE, FittingConfig())
        assert fit.c_star == 2 and len(fit.lines) == 1
        assert not np.any((fit.kept_rows >= 200) & (fit.kept_rows < 230))
        assert abs(fit.lines[0].direction_px[0]) < 1e-9

    def test_dashed_line_gaps_are_skipped_and_extent_spans_dashes(self):
        segs = [((200, v), (200, v + 60)) for v in range(0, 600, 120)]
        fit = fit_scanlines(line_mask(SHAPE, segs), LANE, FittingConfig())
        assert len(fit.lines) == 1
        assert fit.lines[0].length_px > 450

    def test_too_few_kept_rows_gives_no_line(self):
        m = line_mask(SHAPE, [((100, 300), (100, 302))])
        assert fit_scanlines(m, LANE, FittingConfig(min_scan_rows=3)).lines == []

    def test_empty_mask(self):
        fit = fit_scanlines(np.zeros(SHAPE, bool), LANE, FittingConfig())
        assert fit.lines == [] and fit.c_star == 0

    def test_paper_limitation_majority_count_wins(self):
        # line A spans all rows, line B only the top quarter: c* = 2, B's scan lines are abandoned
        m = line_mask(SHAPE, [((100, 0), (100, 599)), ((300, 0), (300, 150))])
        fit = fit_scanlines(m, LANE, FittingConfig())
        assert fit.c_star == 2 and len(fit.lines) == 1

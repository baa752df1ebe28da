"""Block-bootstrap intervals of FD / MD, alone and paired (linemark/eval/bootstrap.py)."""

from __future__ import annotations

import numpy as np
import pytest

from linemark.eval.bootstrap import TYPES, counts_array, paired_difference, rate_intervals, verdict

BOUNDARY = TYPES.index("vehicle_boundary")


def rows_of(per_frame_boundary):
    """Count rows with only boundary lines: per frame (detections, false, gt lines, missed)."""
    out = []
    for f, c in enumerate(per_frame_boundary):
        row = [f] + [0] * (4 * len(TYPES))
        row[1 + 4 * BOUNDARY: 1 + 4 * BOUNDARY + 4] = list(c)
        out.append(row)
    return out


def test_rows_are_split_into_frames_and_counts_and_checked():
    frames, counts = counts_array(rows_of([(2, 1, 2, 0), (1, 0, 2, 1)]))
    assert frames.tolist() == [0, 1]
    assert counts.shape == (2, len(TYPES), 4) and counts[1, BOUNDARY].tolist() == [1, 0, 2, 1]
    with pytest.raises(ValueError, match="width"):
        counts_array([[0, 1, 2]])
    assert counts_array([])[1].shape == (0, len(TYPES), 4)


def test_the_same_rate_in_every_block_has_no_spread():
    iv = rate_intervals(rows_of([(4, 1, 2, 1)] * 200), block_frames=20)
    assert iv["vehicle_boundary"] == {"fd_pct": [25.0, 25.0], "md_pct": [50.0, 50.0]}
    assert iv["parking"] == {"fd_pct": None, "md_pct": None}          # no detection, no line: no rate


def test_blocks_that_differ_give_an_interval_around_the_figure():
    # 10 blocks of 20 frames: half of them all false, half all correct -> FD 50 %
    per = [(1, 1 if (f // 20) % 2 else 0, 1, 0) for f in range(200)]
    lo, hi = rate_intervals(rows_of(per), block_frames=20)["vehicle_boundary"]["fd_pct"]
    assert lo < 50.0 < hi and hi - lo > 15
    # the same frames in blocks of one frame look independent: a much narrower interval
    lo1, hi1 = rate_intervals(rows_of(per), block_frames=1)["vehicle_boundary"]["fd_pct"]
    assert hi1 - lo1 < 0.6 * (hi - lo)


def test_paired_difference_of_a_run_with_itself_is_zero():
    per = [(1, f % 3 == 0, 1, f % 5 == 0) for f in range(120)]
    d = paired_difference(rows_of(per), rows_of(per))["vehicle_boundary"]
    assert d["fd_pct"]["diff"] == 0 and d["fd_pct"]["interval"] == [0.0, 0.0]
    assert verdict(d["md_pct"]["interval"]) == "within noise"


def test_a_run_worse_in_every_block_is_higher_even_when_the_blocks_vary_a_lot():
    # A: whole blocks of 20 frames with 0 or 2 of 3 detections false (the blocks decide); B: one more false
    # detection every fourth frame
    block = np.random.default_rng(1).integers(0, 2, size=10)
    a = [(3, 2 * int(block[f // 20]), 2, 0) for f in range(200)]
    b = [(3, n + (f % 4 == 0), 2, 0) for f, (_, n, _, _) in enumerate(a)]
    d = paired_difference(rows_of(a), rows_of(b), block_frames=20)["vehicle_boundary"]["fd_pct"]
    assert d["diff"] > 0 and d["interval"][0] > 0 and verdict(d["interval"]) == "higher"
    # unpaired, the two runs' own intervals overlap: the pairing is what tells them apart
    ia = rate_intervals(rows_of(a), block_frames=20)["vehicle_boundary"]["fd_pct"]
    ib = rate_intervals(rows_of(b), block_frames=20)["vehicle_boundary"]["fd_pct"]
    assert ib[0] < ia[1]


def test_runs_of_other_frames_are_refused():
    with pytest.raises(ValueError, match="different frames"):
        paired_difference(rows_of([(1, 0, 1, 0)] * 3), rows_of([(1, 0, 1, 0)] * 4))


def test_verdicts():
    assert verdict([-2.0, -0.5]) == "lower" and verdict([0.1, 3.0]) == "higher"
    assert verdict([-1.0, 1.0]) == "within noise" and verdict(None) == "n/a"


def test_the_p95_reduction_interval_is_exact_for_a_uniform_gain_and_wide_for_a_few_frames():
    from linemark.eval.bootstrap import p95_reduction_interval

    rng = np.random.default_rng(0)
    frames = np.repeat(np.arange(200), 3)
    raw = rng.gamma(2.0, 1.0, size=(len(frames), 2))
    iv = p95_reduction_interval(frames, raw, raw / 2, block_frames=20)
    assert iv["dC0"] == pytest.approx([50.0, 50.0]) and iv["dC1"] == pytest.approx([50.0, 50.0])
    # the gain only in the tail of one block of frames: the figure depends on whether that block is drawn
    filt = raw.copy()
    late = frames >= 180
    filt[late] = raw[late] / 4
    raw[late] *= 3                                      # that block holds the raw tail
    lo, hi = p95_reduction_interval(frames, raw, filt, block_frames=20)["dC1"]
    assert lo < 10 < 40 < hi
    assert p95_reduction_interval([0], [[1.0, 1.0]], [[1.0, 1.0]]) == {"dC0": None, "dC1": None}

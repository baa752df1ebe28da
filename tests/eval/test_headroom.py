"""The filtering backend's headroom (linemark/eval/headroom.py)."""

import numpy as np
import pytest
from test_matching import SPEC, det, seg

from linemark.eval.headroom import PAINTED, causal_mean, headroom, line_tracks
from linemark.eval.matching import match_frame
from linemark.eval.metrics import LineScorer


def scorer(rows):
    """rows: (frame, type, gt id, signed dC0, signed dC1) -> a LineScorer holding them."""
    sc = LineScorer(SPEC)
    for fr, t, gid, d0, d1 in rows:
        sc.errors.append((fr, t, gid, abs(d0), abs(d1)))
        sc.signed.append((d0, d1))
    return sc


def test_the_scorer_keeps_the_sign_of_each_error():
    sc = LineScorer(SPEC)
    g = [seg(1, (-5, 2.0), (5, 2.0), 7)]
    for fr, y in ((0, 2.06), (1, 1.94)):
        d = det([(1, (-5, y), (5, y))])
        sc.add(fr, d, match_frame(d, g))
    (a0, a1), (b0, b1) = sc.signed
    assert a1 == pytest.approx(-b1) and abs(a1) == pytest.approx(0.06 / 0.03, rel=1e-6)
    assert [e[4] for e in sc.errors] == pytest.approx([abs(a1), abs(b1)])


def test_tracks_split_at_gaps_and_keep_one_row_per_frame():
    sc = scorer([(0, 1, 5, 0.0, 1.0), (1, 1, 5, 0.0, 2.0), (1, 1, 5, 0.0, -0.5), (4, 1, 5, 0.0, 3.0),
                 (0, 3, 5, 0.0, 9.0), (0, 4, 1, 0.0, 9.0)])
    tr = line_tracks(sc, (1,), max_gap=1)
    assert [t[:, 1].tolist() for t in tr] == [[1.0, -0.5], [3.0]]      # the smaller |dC1| of frame 1; gap 1 -> 4
    assert len(line_tracks(sc, (1,), max_gap=3)) == 1
    assert len(line_tracks(sc, PAINTED, max_gap=1)) == 3                        # type 3 is painted, the boundary (4) is not


def test_causal_mean_averages_the_last_w_rows():
    e = np.array([[1.0], [3.0], [5.0], [7.0]])
    assert causal_mean(e, 2)[:, 0].tolist() == [1.0, 2.0, 4.0, 6.0]
    assert causal_mean(e, 10)[:, 0].tolist() == [1.0, 2.0, 3.0, 4.0]


def test_white_noise_has_headroom_and_a_constant_bias_has_none():
    rng = np.random.default_rng(0)
    white = scorer([(f, 1, 1, float(x), float(y)) for f, (x, y) in enumerate(rng.normal(0, 1, (400, 2)))])
    h = headroom(white, (1,))
    assert h["n"] == 400 and h["tracks"] == 1
    assert abs(h["lag1_autocorr"]["dC1"]) < 0.15 and h["bias_share"]["dC1"] < 0.05
    assert h["p95_reduction_pct"]["20"]["dC1"] > 60 > h["p95_reduction_pct"]["5"]["dC1"] > 40
    bias = scorer([(f, 1, g, 0.01, 2.0 * (-1) ** g) for g in range(3) for f in range(50)])
    hb = headroom(bias, (1,))
    assert hb["bias_share"]["dC1"] == pytest.approx(1.0)
    assert hb["lag1_autocorr"]["dC1"] is None                       # no variation about the track means
    assert hb["p95_reduction_pct"]["20"]["dC1"] == pytest.approx(0.0, abs=1e-9)


def test_slowly_varying_errors_have_little_headroom():
    f = np.arange(300)
    slow = scorer([(int(i), 1, 1, 0.0, float(np.sin(i / 15.0))) for i in f])
    h = headroom(slow, (1,))
    assert h["lag1_autocorr"]["dC1"] > 0.9
    assert h["p95_reduction_pct"]["5"]["dC1"] < 5


def test_too_few_rows_give_no_figures():
    h = headroom(scorer([(0, 1, 1, 0.1, 0.2)]), (1,))
    assert h["n"] == 1 and h["lag1_autocorr"]["dC1"] is None and h["p95_reduction_pct"]["5"]["dC0"] is None

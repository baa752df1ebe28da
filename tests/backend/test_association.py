"""Assignment with gating (linemark/backend/association.py)."""

import numpy as np

from linemark.backend.association import assign


def test_optimal_not_greedy():
    cost = np.array([[1.0, 2.0], [1.5, 10.0]])
    a = assign(cost, gate=20)
    assert sorted(map(tuple, a.pairs.tolist())) == [(0, 1), (1, 0)]    # total 3.5 < greedy 11


def test_gate_leaves_unmatched():
    a = assign(np.array([[5.0, 50.0]]), gate=10)
    assert a.pairs.tolist() == [[0, 0]] and a.unmatched_detections.tolist() == [1]
    b = assign(np.array([[50.0]]), gate=10)
    assert len(b.pairs) == 0 and b.unmatched_tracks.tolist() == [0] and b.unmatched_detections.tolist() == [0]


def test_nan_cost_forbidden_and_empty():
    a = assign(np.array([[np.nan]]), gate=10)
    assert len(a.pairs) == 0
    e = assign(np.zeros((0, 3)), gate=10)
    assert e.unmatched_detections.tolist() == [0, 1, 2]

"""The backend's batched / scalar fast paths give the results of the per-track code and of filterpy."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from linemark.backend.association import _FORBIDDEN, assign
from linemark.backend.kalman import predict_state, predict_states
from linemark.backend.tracker import kf_update_batch


def test_predict_states_equals_predict_state_per_track():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 9))
        x = np.stack([rng.normal(0, 100, n), rng.normal(0, 100, n), rng.normal(0, 150, n), rng.normal(0, 0.6, n)], 1)
        axis_u = rng.random(n) < 0.4
        psi, t_m = float(rng.normal(0, 0.1)), rng.normal(0, 0.5, 2)
        X2, F = predict_states(x, psi, t_m, axis_u, 0.03)
        for i in range(n):
            x2, f = predict_state(x[i], psi, t_m, "u" if axis_u[i] else "v", 0.03)
            assert np.array_equal(X2[i], x2) and np.array_equal(F[i], f)


def _filter(rng):
    kf = KalmanFilter(dim_x=4, dim_z=4)
    kf.x = rng.normal(0, 10, (4, 1))
    a = rng.normal(0, 1, (4, 4))
    kf.P = a @ a.T + np.eye(4)
    kf.R = np.diag(rng.uniform(0.1, 4, 4))
    kf.H = np.eye(4)
    kf.F = np.eye(4)
    return kf


def test_kf_update_batch_equals_filterpy_update():
    rng = np.random.default_rng(1)
    for n in (1, 2, 7):
        mine = [_filter(np.random.default_rng(100 + k)) for k in range(n)]
        ref = [_filter(np.random.default_rng(100 + k)) for k in range(n)]
        z = rng.normal(0, 10, (n, 4))
        kf_update_batch(mine, z)
        for a, b, zi in zip(mine, ref, z, strict=True):
            b.update(zi)
            for attr in ("x", "P", "y", "S", "SI", "K", "z", "x_post", "P_post"):
                va, vb = getattr(a, attr), getattr(b, attr)
                assert va.shape == vb.shape, attr
                assert np.allclose(va, vb, rtol=1e-13, atol=1e-13), attr
            assert a.log_likelihood == pytest.approx(b.log_likelihood)     # the lazily computed values still work


def _ref_assign(cost, gate):
    c = np.where(np.isfinite(cost) & (cost <= gate), cost, _FORBIDDEN)
    rows, cols = linear_sum_assignment(c)
    ok = c[rows, cols] < _FORBIDDEN
    return np.stack([rows[ok], cols[ok]], axis=1)


def test_assign_fast_path_equals_hungarian():
    rng = np.random.default_rng(2)
    fast = 0
    for _ in range(500):
        t, d = rng.integers(1, 6, 2)
        cost = rng.uniform(0, 60, (t, d))
        cost[rng.random((t, d)) < 0.1] = np.nan
        a = assign(cost, 30.0)
        ref = _ref_assign(cost, 30.0)
        assert np.array_equal(a.pairs, ref)
        assert a.unmatched_tracks.tolist() == sorted(set(range(t)) - set(ref[:, 0].tolist()))
        assert a.unmatched_detections.tolist() == sorted(set(range(d)) - set(ref[:, 1].tolist()))
        allowed = np.isfinite(cost) & (cost <= 30.0)
        fast += int(allowed.sum(0).max() <= 1 and allowed.sum(1).max() <= 1)
    assert fast > 50          # the fast path (at most one allowed partner each) was exercised
    a = assign(np.array([[-np.inf, 1.0]]), 30.0)                 # -inf is not a finite cost: forbidden
    assert a.pairs.tolist() == [[0, 1]]

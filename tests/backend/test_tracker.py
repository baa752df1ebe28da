"""Tracker lifecycle and filtering (linemark/backend/tracker.py)."""

import numpy as np
import pytest
from _backend_helpers import SPEC, dets_from_ego, pose, visible, world_to_ego
from hypothesis import given, settings
from hypothesis import strategies as st

from linemark.backend import BackendConfig, LineTracker
from linemark.errors import ConfigError
from linemark.structures import LineDetections

# world: two lane lines (type 2) at y = +-1.8 and a median (3) at y = -5, along x
WORLD = [(2, (-50, 1.8), (200, 1.8)), (2, (-50, -1.8), (200, -1.8)), (3, (-50, -5.0), (200, -5.0))]


def frame_dets(k, speed=0.2, noise=0.0, rng=None):
    T = pose(k * speed)
    segs = visible(world_to_ego(WORLD, T))
    if noise and rng is not None:
        segs = [(t, (a[0], a[1] + rng.normal(0, noise)), (b[0], b[1] + rng.normal(0, noise))) for t, a, b in segs]
    return dets_from_ego(segs), T


def run(tr, frames, dt=0.1, **kw):
    outs = []
    for k in range(frames):
        d, T = frame_dets(k, **kw)
        outs.append(tr.step(d, T, k * dt))
    return outs


def test_several_lines_of_one_type_tracked_with_stable_ids():
    tr = LineTracker(SPEC)
    outs = run(tr, 20)
    assert len(tr.tracks) == 3
    ids = [set(o.filtered.track_id.tolist()) for o in outs]
    assert all(s == ids[0] for s in ids) and len(ids[0]) == 3
    last = outs[-1].filtered
    assert sorted(np.round(last.lateral_m, 3).tolist()) == [-5.0, -1.8, 1.8]
    assert np.all(last.accepted) and np.all(last.sigma < 1.0)


def test_birth_confirmation_and_death():
    tr = LineTracker(SPEC, BackendConfig(confirm_hits=3, max_misses=2))
    run(tr, 3)
    d_new = dets_from_ego([(1, (-5, 6.0), (5, 6.0))])
    T = pose(3 * 0.2)
    both = LineDetections.concat([frame_dets(3)[0], d_new])
    o = tr.step(both, T, 0.3)
    assert any("born (parking)" in e for e in o.events)
    assert 1 not in o.filtered.type.tolist()        # tentative: not yet published
    for k in (4, 5):
        both = LineDetections.concat([frame_dets(k)[0], dets_from_ego([(1, (-5, 6.0), (5, 6.0))])])
        # the parking line is static in ego -> it moves in the world; make it static in world instead
    park_world = [(1, (-5 + 0.6, 6.0), (5 + 0.6, 6.0))]
    for k in (4, 5):
        T = pose(k * 0.2)
        both = LineDetections.concat([frame_dets(k)[0], dets_from_ego(world_to_ego(park_world, T))])
        o = tr.step(both, T, k * 0.1)
    assert any("confirmed" in e for e in o.events)
    assert 1 in o.filtered.type.tolist()
    # the parking line disappears: coasts, then dies after max_misses + 1 frames
    died_at = None
    for k in range(6, 12):
        o = tr.step(frame_dets(k)[0], pose(k * 0.2), k * 0.1)
        if any("died" in e for e in o.events):
            died_at = k
            break
    assert died_at == 6 + 2
    assert all(t.type != 1 for t in tr.tracks)


def test_tentative_track_dies_at_first_miss():
    tr = LineTracker(SPEC)
    run(tr, 2)
    o = tr.step(LineDetections.concat([frame_dets(2)[0], dets_from_ego([(1, (-5, 6.0), (5, 6.0))])]), pose(0.4), 0.2)
    assert any("born" in e for e in o.events)
    o = tr.step(frame_dets(3)[0], pose(0.6), 0.3)
    assert any("died" in e for e in o.events)


def test_outlier_rejected_and_track_coasts():
    tr = LineTracker(SPEC)
    run(tr, 10)
    d, T = frame_dets(10)
    bad = dets_from_ego([(2, (-8, 1.8 + 0.35), (8, 1.8 + 0.35)), (2, (-8, -1.8), (8, -1.8)), (3, (-8, -5.0), (8, -5.0))])
    o = tr.step(bad, T, 1.0)
    left = o.raw.lateral_m > 0
    assert not o.raw.accepted[left][0] and o.raw.sigma[left][0] > BackendConfig().sigma_threshold
    assert np.all(o.raw.accepted[~left])
    # the published left line is the coasting prediction, still at 1.8 m
    f = o.filtered
    assert f.lateral_m[f.lateral_m > 0][0] == pytest.approx(1.8, abs=0.02)
    assert not f.accepted[f.lateral_m > 0][0]


def test_filtering_reduces_noise():
    rng = np.random.default_rng(1)
    tr = LineTracker(SPEC)
    raw_err, filt_err = [], []
    for k in range(150):
        d, T = frame_dets(k, noise=0.05, rng=rng)
        o = tr.step(d, T, k * 0.1)
        if k > 20:
            raw_err += np.abs(np.abs(o.raw.lateral_m) - np.array([1.8, 1.8, 5.0])[np.argsort(np.argsort(np.abs(o.raw.lateral_m)))]).tolist()
            f = o.filtered
            filt_err += np.abs(np.abs(f.lateral_m) - np.array([1.8, 1.8, 5.0])[np.argsort(np.argsort(np.abs(f.lateral_m)))]).tolist()
    assert np.percentile(filt_err, 95) < 0.7 * np.percentile(raw_err, 95)


def test_nan_detection_ignored():
    tr = LineTracker(SPEC)
    run(tr, 3)
    d, T = frame_dets(3)
    h = d.heading_rad.copy()
    h[0] = np.nan
    fields = {k: getattr(d, k) for k in d.__dataclass_fields__}
    o = tr.step(LineDetections(**{**fields, "heading_rad": h}), T, 0.3)
    assert not o.raw.accepted[0] and np.isnan(o.raw.sigma[0])
    assert len(o.filtered) == 3                       # its track coasts
    assert all(np.all(np.isfinite(t.kf.P)) for t in tr.tracks)


def test_missing_odometry_coasts_on_last_motion():
    tr = LineTracker(SPEC)
    run(tr, 5)
    d, _ = frame_dets(5)
    o = tr.step(d, None, 0.5)
    assert any("no odometry" in e for e in o.events)
    assert np.all(o.raw.accepted)                    # last motion extrapolated: still consistent
    d, T = frame_dets(6)
    o = tr.step(d, T, 0.6)
    assert np.all(o.raw.accepted) and np.all(o.raw.sigma < 2.0)


def test_gap_resets():
    tr = LineTracker(SPEC)
    run(tr, 5)
    ids_before = {t.track_id for t in tr.tracks}
    d, T = frame_dets(30)
    o = tr.step(d, T, 3.0)
    assert any("reset" in e for e in o.events)
    assert ids_before.isdisjoint({t.track_id for t in tr.tracks})
    assert len(o.filtered) == 3                       # first frame after a reset publishes at once


def test_empty_frames():
    tr = LineTracker(SPEC)
    o = tr.step(LineDetections.empty(), pose(0), 0.0)
    assert len(o.raw) == 0 and len(o.filtered) == 0


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.5, 1.0), st.floats(-0.1, 0.1), st.floats(-0.15, 0.15),
                          st.floats(-0.3, 0.3), st.booleans()), min_size=1, max_size=25))
def test_covariance_stays_spd(motions):
    """Random ego motions, detection noise and dropped frames: every P stays symmetric positive definite."""
    tr = LineTracker(SPEC)
    T = pose(0)
    t = 0.0
    for dx, dy, dyaw, noise, drop in motions:
        T = T @ pose(dx, dy, dyaw)
        t += 0.1
        segs = visible(world_to_ego(WORLD, T), half_len=8.0)
        segs = [(k, (a[0], a[1] + noise), (b[0], b[1] - noise)) for k, a, b in segs]
        d = dets_from_ego(segs) if (segs and not drop) else LineDetections.empty()
        tr.step(d, None if drop else T, t)
        for trk in tr.tracks:
            P = trk.kf.P
            assert np.allclose(P, P.T)
            assert np.all(np.linalg.eigvalsh(P) > 0)


def test_clip_to_bev_rect():
    from linemark.backend.tracker import _clip_to_rect
    p, d = np.array([100.0, 300.0]), np.array([0.0, -1.0])
    t0, t1 = _clip_to_rect(p, d, -1000, 1000, 480, 600)
    assert t0 == pytest.approx(-299.5) and t1 == pytest.approx(300.5)
    t0, t1 = _clip_to_rect(np.array([-5.0, 300.0]), d, -10, 10, 480, 600)   # entirely left of the BEV
    assert t1 <= t0


def test_coasting_track_leaving_the_bev_is_not_published():
    tr = LineTracker(SPEC, BackendConfig(publish_coast_frames=50, max_misses=60))
    # a short transverse line 6 m ahead, seen for 3 frames, then never again while the ego drives on
    seg_world = [(2, (6.0, -1.0), (6.0, 1.0))]
    for k in range(3):
        T = pose(k * 0.5)
        tr.step(dets_from_ego(world_to_ego(seg_world, T)), T, k * 0.1)
    published_at = []
    for k in range(3, 40):
        o = tr.step(LineDetections.empty(), pose(k * 0.5), k * 0.1)
        published_at.append(len(o.filtered))
    # it is behind the BEV's rear edge (x < -9 m) once the ego passed x = 15 m (k = 30)
    assert published_at[0] == 1 and published_at[-1] == 0
    assert all(n == 0 for n in published_at[30 - 3 + 1:])


def boundary_dets(T, cars_world, pad=0.9):
    """The virtual boundary line (type 4) of world-fixed key points, parallel to the ego heading."""
    pts = world_to_ego([(4, c, c) for c in cars_world], T)
    xs = [a[0] for _, a, _ in pts]
    y = float(np.mean([a[1] for _, a, _ in pts]))
    return dets_from_ego([(4, (min(xs) - pad, y), (max(xs) + pad, y))])


def test_boundary_line_keeps_the_ego_heading_while_the_ego_turns():
    # the ego turns left at 5 deg per frame past a row of cars: the virtual line stays parallel to the ego
    # (slope 0) while its lateral offset changes; predicting it as a world-fixed line would reject it
    cars = [(-2.0, 4.0), (2.0, 4.2)]
    tr = LineTracker(SPEC)
    for k in range(12):
        T = pose(0.1 * k, yaw=np.deg2rad(5.0 * k))
        o = tr.step(boundary_dets(T, cars), T, 0.1 * k)
        assert np.all(o.raw.accepted), o.events
        if k >= 1:
            assert len(o.filtered) == 1
            assert o.filtered.heading_rad[0] == pytest.approx(0.0, abs=1e-9)
            assert o.filtered.lateral_m[0] == pytest.approx(o.raw.lateral_m[0], abs=0.05)
    assert len({t.track_id for t in tr.tracks}) == 1


def test_boundary_line_jump_taken_over_at_once_and_not_coasted():
    # a nearer car enters: the boundary line jumps; the challenger replaces the old line in the same
    # frame (boundary_confirm_hits = 1); when the cars leave, nothing coasts (boundary_publish_coast_frames = 0)
    tr = LineTracker(SPEC)
    for k in range(5):
        tr.step(boundary_dets(pose(0.0), [(-2.0, 5.0), (2.0, 5.0)]), pose(0.0), 0.1 * k)
    # 0.4 m nearer: within the gate, over the boundary sigma threshold -> rejected, a challenger, published at once
    o = tr.step(boundary_dets(pose(0.0), [(0.0, 4.6)]), pose(0.0), 0.5)
    assert not o.raw.accepted[0] and any("challenger" in e for e in o.events)
    assert o.filtered.lateral_m.tolist() == pytest.approx([4.6], abs=1e-6)
    # 1 m nearer: beyond the gate -> a new track, published at once; the old one is not coasted
    o = tr.step(boundary_dets(pose(0.0), [(0.0, 3.75)]), pose(0.0), 0.6)
    assert any("born (vehicle_boundary)" in e for e in o.events)
    assert o.filtered.lateral_m.tolist() == pytest.approx([3.75], abs=1e-6)
    o = tr.step(LineDetections.empty(), pose(0.0), 0.7)
    assert len(o.filtered) == 0
    # painted lines still coast (publish_coast_frames = 3)
    tr = LineTracker(SPEC)
    run(tr, 5)
    o = tr.step(LineDetections.empty(), pose(5 * 0.2), 0.5)
    assert len(o.filtered) == 3


def test_boundary_lifecycle_fields_are_validated():
    with pytest.raises(Exception, match="boundary_confirm_hits"):
        BackendConfig(boundary_confirm_hits=0)
    with pytest.raises(Exception, match="boundary_sigma_threshold"):
        BackendConfig(boundary_sigma_threshold=40.0)          # above the gate


def test_boundary_noise_within_its_threshold_is_smoothed():
    # +-0.07 m of key-point jitter (sigma up to ~9.5 px > the painted-line threshold 8, < the boundary's 12) updates
    # the track instead of restarting it, so the published line is smoothed
    rng = np.random.default_rng(0)
    tr = LineTracker(SPEC)
    ids, err_raw, err_f = set(), [], []
    for k in range(30):
        y = 5.0 + rng.choice([-0.07, 0.07])
        o = tr.step(boundary_dets(pose(0.0), [(0.0, y)]), pose(0.0), 0.1 * k)
        ids |= set(o.filtered.track_id.tolist())
        err_raw.append(abs(y - 5.0))
        err_f.append(abs(o.filtered.lateral_m[0] - 5.0))
    assert len(ids) == 1
    assert np.mean(err_f[10:]) < 0.7 * np.mean(err_raw[10:])


def _lateral_after_step(cfg, length_m, shift_m=0.1, frames=6):
    """The filtered lateral offset of one lane line at y = 1.8 m (ego still) after ``frames`` detections of it 16 m
    long and then one ``length_m`` long at ``1.8 + shift_m`` (sigma 6.7 px: accepted)."""
    tr = LineTracker(SPEC, cfg)
    T = pose(0.0)
    for k in range(frames):
        tr.step(dets_from_ego([(2, (-8.0, 1.8), (8.0, 1.8))]), T, k * 0.1)
    h = length_m / 2
    out = tr.step(dets_from_ego([(2, (-h, 1.8 + shift_m), (h, 1.8 + shift_m))]), T, frames * 0.1)
    return float(out.filtered.lateral_m[0])


def test_a_short_detection_moves_the_filtered_line_less():
    on = BackendConfig(meas_ref_length_m=8.0, meas_length_power=2.0)
    off = BackendConfig(meas_ref_length_m=0.0)
    moved = {(name, L): abs(_lateral_after_step(cfg, L)) - 1.8 for name, cfg in (("on", on), ("off", off)) for L in (2.0, 16.0)}
    # without the length model both measurements weigh the same; with it the 2 m one weighs (8 / 2)^2 = 16 times less
    assert moved[("off", 2.0)] == pytest.approx(moved[("off", 16.0)], abs=1e-9)
    assert moved[("on", 16.0)] == pytest.approx(moved[("off", 16.0)], abs=1e-9)     # at or above the reference: as before
    assert 0.0 < moved[("on", 2.0)] < 0.25 * moved[("on", 16.0)]


def test_a_track_born_from_a_short_detection_starts_uncertain():
    cfg = BackendConfig(meas_ref_length_m=8.0, meas_length_power=2.0)
    tr = LineTracker(SPEC, cfg)
    tr.step(dets_from_ego([(2, (-1.0, 1.8), (1.0, 1.8)), (2, (-8.0, -1.8), (8.0, -1.8))]), pose(0.0), 0.0)
    short, long_ = sorted(tr.tracks, key=lambda t: float(np.hypot(*(t.extent_m[1] - t.extent_m[0]))))
    np.testing.assert_allclose(short.kf.P, 16.0 * long_.kf.P)
    np.testing.assert_allclose(short.kf.R, 16.0 * long_.kf.R)


def test_length_model_fields_are_validated():
    with pytest.raises(ConfigError, match="meas_ref_length_m"):
        BackendConfig(meas_ref_length_m=-1.0)
    with pytest.raises(ConfigError, match="meas_length_power"):
        BackendConfig(meas_length_power=-0.5)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="meas_ref_length_m"):
            BackendConfig(meas_ref_length_m=bad)

"""The vectorised fitting code gives the results of the straightforward per-line / per-group /
per-camera code it replaced (kept here as the reference): same pixels, same lines to rounding."""

import cv2
import numpy as np
import pytest
from _fitting_masks import line_mask

from linemark.fitting import boundary, gaps, parking
from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine, extent_along, fit_u_of_v, line_from_u_of_v, to_detections
from linemark.fitting.oriented import rotation_to_vertical
from linemark.fitting.scanline import fit_scanlines, most_frequent_count, scan_runs
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.landmarks import LandmarkType
from linemark.structures import LineDetections, VehicleBoxes

RNG_SEEDS = range(12)


def _random_lines_mask(rng, shape=(600, 480), n=6, width=(2, 9)):
    h, w = shape
    segs = []
    for _ in range(n):
        u0, u1 = rng.uniform(-50, w + 50, 2)
        v0, v1 = rng.uniform(-50, h + 50, 2)
        segs.append(((u0, v0), (u1, v1)))
    m = np.zeros(shape, np.uint8)
    for a, b in segs:
        cv2.line(m, tuple(int(x) for x in a), tuple(int(x) for x in b), 1, int(rng.integers(*width)))
    return m.astype(bool)


# ------------------------------------------------------------------ Algorithm 1
def _ref_scan_runs(mask, interval_px, min_run_px=1):
    h, w = mask.shape
    rows = np.arange(interval_px // 2, h, interval_px)
    sub = np.zeros((len(rows), w + 2), np.int8)
    sub[:, 1:-1] = mask[rows]
    nz = np.flatnonzero(np.diff(sub, axis=1))
    starts, ends = nz[0::2], nz[1::2]
    rs, us, ue = starts // (w + 1), starts % (w + 1), ends % (w + 1) - 1
    keep = (ue - us + 1) >= min_run_px
    return rows, rs[keep], us[keep].astype(np.float64), ue[keep].astype(np.float64)


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("interval,min_run", [(4, 1), (3, 2), (1, 1)])
def test_scan_runs_equal_reference(seed, interval, min_run):
    rng = np.random.default_rng(seed)
    m = _random_lines_mask(rng)
    m[:, :3] |= rng.random((m.shape[0], 3)) > 0.5          # runs touching the left and right borders
    m[:, -2:] |= rng.random((m.shape[0], 2)) > 0.5
    runs = scan_runs(m, interval, min_run)
    rows, rs, us, ue = _ref_scan_runs(m, interval, min_run)
    assert np.array_equal(runs.rows, rows) and np.array_equal(runs.run_scan, rs)
    assert np.array_equal(runs.start_u, us) and np.array_equal(runs.end_u, ue)


@pytest.mark.parametrize("seed", range(4))
def test_scan_runs_of_a_class_id_equal_runs_of_its_mask(seed):
    rng = np.random.default_rng(seed)
    labels = np.zeros((600, 480), np.uint8)
    for k in (1, 2, 3):
        labels[_random_lines_mask(rng, n=3)] = k
    for k in (0, 1, 2, 3, 4):
        a, b = scan_runs(labels, 4, 1, class_id=k), scan_runs(labels == k, 4, 1)
        assert np.array_equal(a.rows, b.rows) and np.array_equal(a.run_scan, b.run_scan)
        assert np.array_equal(a.start_u, b.start_u) and np.array_equal(a.end_u, b.end_u)


def test_most_frequent_count_equals_unique_mode():
    rng = np.random.default_rng(0)
    for _ in range(200):
        counts = 2 * rng.integers(0, 5, rng.integers(0, 30))
        nz = counts[counts > 0]
        if len(nz) == 0:
            ref = 0
        else:
            v, f = np.unique(nz, return_counts=True)
            ref = int(v[f == f.max()].max())
        assert most_frequent_count(counts) == ref


def _ref_fit_scanlines(runs, landmark, cfg):
    counts = runs.counts
    c_star = most_frequent_count(counts)
    kept = np.nonzero(counts == c_star)[0] if c_star else np.zeros(0, np.int64)
    if c_star == 0 or len(kept) < cfg.min_scan_rows:
        return []
    sel = np.isin(runs.run_scan, kept)
    n_lines = c_star // 2
    starts = runs.start_u[sel].reshape(len(kept), n_lines)
    ends = runs.end_u[sel].reshape(len(kept), n_lines)
    v_rows = runs.rows[kept].astype(np.float64)
    centres = runs.centres_uv()
    lines = []
    for k in range(n_lines):
        a, c = fit_u_of_v(np.concatenate([starts[:, k], ends[:, k]]), np.concatenate([v_rows, v_rows]))
        point, direction = line_from_u_of_v(a, c, float(v_rows.mean()))
        t0, t1, n = extent_along(point, direction, centres, cfg.extent_tolerance_px)
        if n:
            lines.append(FittedLine(landmark, point, direction, t0, t1, n_points=len(kept)))
    return lines


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_fit_scanlines_equals_per_line_reference(seed):
    rng = np.random.default_rng(seed)
    h, w = 600, 480
    us = np.sort(rng.uniform(20, w - 20, rng.integers(1, 5)))
    segs = [((u, 0), (u + rng.uniform(-60, 60), h - 1)) for u in us]
    m = line_mask((h, w), segs, width=int(rng.integers(2, 8)))
    m |= _random_lines_mask(rng, n=1)                       # some clutter: abandoned scan lines
    cfg = FittingConfig()
    runs = scan_runs(m, cfg.scan_interval_px)
    got = fit_scanlines(m, LandmarkType.LANE, cfg, runs=runs).lines
    ref = _ref_fit_scanlines(runs, LandmarkType.LANE, cfg)
    assert len(got) == len(ref)
    for a, b in zip(got, ref, strict=True):
        assert a.point_px == pytest.approx(b.point_px, abs=1e-9)
        assert a.direction_px == pytest.approx(b.direction_px, abs=1e-12)
        assert (a.t0, a.t1) == pytest.approx((b.t0, b.t1), abs=1e-9) and a.n_points == b.n_points


# ------------------------------------------------------------------ parking
def _ref_longitudinal_runs(mask, axis_angle, min_run_px, row_step):
    vs = np.nonzero(mask.any(axis=1))[0]
    us = np.nonzero(mask.any(axis=0))[0]
    v0, v1, u0, u1 = vs[0], vs[-1] + 1, us[0], us[-1] + 1
    crop = mask[v0:v1, u0:u1].view(np.uint8)
    shift = np.array([u0, v0], np.float64)
    if abs((np.pi / 2 - axis_angle + np.pi / 2) % np.pi - np.pi / 2) < np.deg2rad(0.5):
        R, o, rot = np.eye(2), -shift, crop
    else:
        R, oc, size = rotation_to_vertical(axis_angle, crop.shape)
        o = oc - R @ shift
        rot = cv2.warpAffine(crop, np.hstack([R, oc[:, None]]), size, flags=cv2.INTER_NEAREST)
    kernel = np.ones((max(int(np.ceil(min_run_px / row_step)), 1), 1), np.uint8)
    return cv2.morphologyEx(np.ascontiguousarray(rot[::row_step]), cv2.MORPH_OPEN, kernel) > 0, R, o


def _ref_fit_groups(kept, R, o, cfg, row_step):
    cols = np.nonzero(kept.any(axis=0))[0]
    if len(cols) == 0:
        return []
    splits = np.nonzero(np.diff(cols) > cfg.parking_group_gap_px)[0] + 1
    lines = []
    for group in np.split(cols, splits):
        vs, us = np.nonzero(kept[:, group[0]: group[-1] + 1])
        if len(vs) < 2:
            continue
        vs = vs * row_step
        us = us + group[0]
        if vs.max() - vs.min() < 1:
            continue
        a, c = fit_u_of_v(us.astype(np.float64), vs.astype(np.float64))
        d_rot = np.array([-a, -1.0]) / np.hypot(a, 1.0)
        v_mid = (vs.min() + vs.max()) / 2.0
        p_rot = np.array([a * v_mid + c, v_mid])
        t = (np.stack([us, vs], axis=1) - p_rot) @ d_rot
        lines.append(FittedLine(LandmarkType.PARKING, R.T @ (p_rot - o), R.T @ d_rot, float(t.min()), float(t.max()),
                                int(len(vs))))
    return lines


def _parking_like_mask(rng, shape=(600, 480)):
    """Longitudinal lines with dividers, tilted, plus clutter."""
    h, w = shape
    tilt = rng.uniform(-80, 80)
    segs = []
    for u in rng.uniform(40, w - 40, rng.integers(1, 4)):
        segs.append(((u, rng.uniform(-20, 200)), (u + tilt, rng.uniform(400, h + 20))))
        side = rng.choice([-1, 1])
        for v in range(int(rng.uniform(0, 80)), h, 83):
            uu = u + tilt * v / h
            segs.append(((uu, v), (uu + side * rng.uniform(60, 160), v + rng.uniform(-20, 20))))
    m = line_mask(shape, segs, width=int(rng.integers(3, 7)))
    return m | _random_lines_mask(rng, shape, n=1, width=(2, 4)), tilt


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("row_step", [1, 2, 3])
def test_longitudinal_runs_and_group_fits_equal_reference(seed, row_step):
    rng = np.random.default_rng(seed)
    m, tilt = _parking_like_mask(rng)
    cfg = FittingConfig()
    true_angle = float(np.mod(np.arctan2(599.0, tilt), np.pi))
    for angle in (np.pi / 2, np.pi / 2 + np.deg2rad(0.3), true_angle, true_angle + rng.uniform(-0.2, 0.2), rng.uniform(0, np.pi)):
        ref_kept, R0, o0 = _ref_longitudinal_runs(m, angle, 40, row_step)
        kept, R, o = parking.longitudinal_runs(m, angle, 40, row_step)
        assert kept.shape == ref_kept.shape and np.array_equal(kept, ref_kept)    # the same pixels
        assert np.array_equal(R, R0) and np.allclose(o, o0, atol=1e-12)
        sub, (k0, c0), R, o, shape = parking._longitudinal_runs(m, parking._bbox(m), angle, 40, row_step)
        k1, c1 = k0 + sub.shape[0], c0 + sub.shape[1]
        assert shape == ref_kept.shape and np.array_equal(sub > 0, ref_kept[k0:k1, c0:c1])
        outside = np.ones(shape, bool)
        outside[k0:k1, c0:c1] = False
        assert not ref_kept[outside].any()                      # nothing kept outside the computed part
        got = parking._fit_groups(sub, R, o, cfg, row_step, k0, c0)
        ref = _ref_fit_groups(ref_kept, R0, o0, cfg, row_step)
        assert len(got) == len(ref)
        for a, b in zip(got, ref, strict=True):
            assert a.n_points == b.n_points
            assert a.point_px == pytest.approx(b.point_px, abs=1e-7)
            assert a.direction_px == pytest.approx(b.direction_px, abs=1e-10)
            assert (a.t0, a.t1) == pytest.approx((b.t0, b.t1), abs=1e-7)


# ------------------------------------------------------------------ boundary
RIG = synthetic_rig((640, 480))


def test_rig_lut_equals_per_camera_ground_lut():
    lut = boundary._rig_lut(RIG)
    rng = np.random.default_rng(0)
    for ci, cam in enumerate(CAMERA_ORDER):
        w, h = RIG[cam].image_size
        px = np.stack([rng.uniform(-20, w + 20, 400), rng.uniform(-20, h + 20, 400)], 1)
        ref = boundary._lut(RIG, cam)(px)
        got = lut(px, np.full(len(px), ci))
        assert np.array_equal(np.isnan(got), np.isnan(ref)) and np.array_equal(np.nan_to_num(got), np.nan_to_num(ref))


def _ref_keypoints(vehicles, rig, cfg):
    ok = vehicles.scores >= cfg.boundary_min_score
    if cfg.boundary_parked_only:
        ok &= vehicles.parked
    v = vehicles[ok]
    legacy = not np.isfinite(vehicles.contact_uv).any()      # no contact points at all: the paper's key point
    pts, cams = [], []
    for ci, cam in enumerate(CAMERA_ORDER):
        sel = v.camera == ci
        if not np.any(sel) or cfg.keypoint_cameras is not None and cam not in cfg.keypoint_cameras:
            continue
        b = v.boxes_xyxy[sel].astype(np.float64)
        kp = v.contact_uv[sel].astype(np.float64)
        w, h = rig[cam].image_size
        has_kp = np.all(np.isfinite(kp), axis=1)
        uncut = (b[:, 3] < h - 1.5) & (b[:, 0] > 0.5) & (b[:, 2] < w - 1.5)
        px = np.where(has_kp[:, None], kp, np.stack([(b[:, 0] + b[:, 2]) / 2.0, b[:, 3]], axis=1))[has_kp | (uncut & legacy)]
        g = boundary._lut(rig, cam)(px)
        good = np.all(np.isfinite(g), axis=1)
        pts.append(g[good])
        cams.append(np.full(int(good.sum()), ci, np.int8))
    if not pts:
        return np.zeros((0, 2)), np.zeros(0, np.int8)
    return np.concatenate(pts), np.concatenate(cams)


def _ref_associate(points_m, camera, radius_m):
    n = len(points_m)
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if n > 1:
        d = np.linalg.norm(points_m[:, None] - points_m[None], axis=2)
        ii, jj = np.nonzero((d < radius_m) & (camera[:, None] != camera[None]))
        for i, j in zip(ii, jj, strict=True):
            if i < j:
                parent[find(i)] = find(j)
    roots = np.array([find(i) for i in range(n)], np.int64)
    _, lab = np.unique(roots, return_inverse=True)
    cnt = np.bincount(lab).astype(np.float64)
    return np.stack([np.bincount(lab, points_m[:, 0]) / cnt, np.bincount(lab, points_m[:, 1]) / cnt], axis=1)


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("no_contact", [0.3, 1.0])
def test_keypoints_and_association_equal_reference(seed, no_contact):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 40))
    x0, y0 = rng.uniform(0, 560, n), rng.uniform(100, 470, n)
    boxes = np.stack([x0, y0, x0 + rng.uniform(10, 120, n), y0 + rng.uniform(5, 60, n)], 1)
    contact = np.stack([x0 + rng.uniform(0, 100, n), y0 + rng.uniform(0, 80, n)], 1)
    contact[rng.random(n) < no_contact] = np.nan
    vb = VehicleBoxes(boxes, rng.uniform(0.2, 1.0, n), rng.integers(0, 4, n), parked=rng.random(n) < 0.8,
                      contact_uv=contact)
    cfg = FittingConfig(keypoint_cameras=("left", "right")) if seed % 2 else FittingConfig()    # the side ones / all
    pts, cams = boundary.vehicle_keypoints(vb, RIG, cfg)
    rp, rc = _ref_keypoints(vb, RIG, cfg)
    assert np.array_equal(pts, rp) and np.array_equal(cams, rc) and cams.dtype == rc.dtype
    # clustered points from several cameras (many merges)
    c = rng.uniform(-6, 6, (12, 2))
    p = np.repeat(c, 3, axis=0) + rng.normal(0, 0.08, (36, 2))
    cam = rng.integers(0, 4, 36).astype(np.int8)
    assert np.allclose(boundary.associate_views(p, cam, 0.25), _ref_associate(p, cam, 0.25), atol=1e-12)
    assert np.allclose(boundary.associate_views(pts, cams, 0.25), _ref_associate(pts, cams, 0.25), atol=1e-12)


# ------------------------------------------------------------------ to_detections
def _ref_to_detections(lines, spec):
    m = spec.m_per_px
    pts = np.array([ln.point_px for ln in lines], np.float64)
    dirs = np.array([ln.direction_px for ln in lines], np.float64)
    heading = np.arctan2(-dirs[:, 0], -dirs[:, 1])
    heading = np.where(heading > np.pi / 2, heading - np.pi, heading)
    heading = np.where(heading <= -np.pi / 2, heading + np.pi, heading)
    perpendicular = np.abs(dirs[:, 1]) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(perpendicular, np.nan, dirs[:, 0] / dirs[:, 1])
        intercept = np.where(perpendicular, np.nan, pts[:, 0] + (spec.ego_v - pts[:, 1]) * slope)
    ends_px = np.array([ln.endpoints_px() for ln in lines])
    ends_m = spec.bev_px_to_ego(ends_px.reshape(-1, 2))[:, :2].reshape(-1, 2, 2)
    return slope, intercept, (spec.ego_u - intercept) * m, heading, ends_m.mean(axis=1), ends_m


def test_to_detections_equals_vectorised_reference():
    rng = np.random.default_rng(3)
    spec = BevSpec()
    ang = np.concatenate([rng.uniform(-np.pi, np.pi, 40), [0.0, np.pi / 2, -np.pi / 2, np.pi, 1e-12]])
    lines = [FittedLine(LandmarkType(int(rng.integers(1, 5))), rng.uniform(0, 480, 2), np.array([np.cos(a), np.sin(a)]),
                        float(rng.uniform(-300, 0)), float(rng.uniform(0, 300)), score=float(rng.random())) for a in ang]
    d = to_detections(lines, spec)
    for got, ref in zip((d.slope_px_per_px, d.intercept_px, d.lateral_m, d.heading_rad, d.center_m, d.extent_m),
                        _ref_to_detections(lines, spec), strict=True):
        assert np.array_equal(np.isnan(got), np.isnan(ref))
        assert np.allclose(np.nan_to_num(got), np.nan_to_num(ref), rtol=1e-12, atol=1e-12)
    assert d.type.tolist() == [int(ln.type) for ln in lines] and d.score.tolist() == [ln.score for ln in lines]


# ------------------------------------------------------------------ gaps
def _ref_have_gaps(labels, cls, lines, tol, gap_px):
    h, w = labels.shape
    out = []
    for ln in lines:
        (pu, pv), (du, dv) = ln.point_px, ln.direction_px
        occupied = []
        for k, t in enumerate(np.arange(ln.t0 - tol, ln.t1 + tol + 3.0, 3.0)):
            for off in (-0.5 * tol, 0.0, 0.5 * tol):
                u, v = int(pu + t * du + off * -dv + 0.5), int(pv + t * dv + off * du + 0.5)
                if 0 <= u < w and 0 <= v < h and labels[v, u] == cls:
                    occupied.append(k)
                    break
        out.append(bool(np.any(np.diff(occupied) * 3.0 > gap_px)))
    return out


def _moments(u, v):
    return [int(x.sum()) for x in (np.ones_like(u), u, v, u * u, v * v, u * v)]


def _ref_cut(labels, cls, ln, tol, gap_px):
    """gaps._cut with the pixels sorted along the line and plain per-piece sums (the code it replaced)."""
    u, v, t = gaps._band_pixels(labels, cls, ln, tol)
    order = np.argsort(t, kind="stable")
    u, v, t = u[order], v[order], t[order]
    bounds = np.concatenate(([0], np.flatnonzero(np.diff(t) > gap_px) + 1, [len(t)]))
    like = tuple(ln.direction_px.tolist())
    out = []
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        pu, pv = u[a:b], v[a:b]
        if len(pu) < 2:
            continue
        (cu, cv), (du, dv) = gaps._principal_line(_moments(pu, pv), like)
        close = np.abs((pv - cv) * du - (pu - cu) * dv) <= tol / 2
        if close.sum() >= 2:
            (cu, cv), (du, dv) = gaps._principal_line(_moments(pu[close], pv[close]), like)
        else:
            close = np.ones(len(pu), bool)
        tt = (pu[close] - cu) * du + (pv[close] - cv) * dv
        out.append((cu, cv, du, dv, float(tt.min()), float(tt.max()), int(close.sum())))
    return out


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_have_gaps_and_cut_equal_reference(seed):
    rng = np.random.default_rng(seed)
    labels = np.zeros((600, 480), np.uint8)
    labels[_random_lines_mask(rng, n=4)] = 1
    labels[rng.random(labels.shape) < 0.002] = 1                  # stray pixels in the bands
    labels[:, rng.integers(0, 480, 3)] = 2                        # another class across
    tol, gap_px = 4.0, 30.0
    lines = []
    for _ in range(5):
        a = rng.uniform(0, np.pi)
        lines.append(FittedLine(LandmarkType.PARKING, rng.uniform([-20, -20], [500, 620]), np.array([np.cos(a), np.sin(a)]),
                                float(rng.uniform(-400, 0)), float(rng.uniform(0, 400))))
    assert gaps._have_gaps(labels, 1, lines, tol, gap_px) == _ref_have_gaps(labels, 1, lines, tol, gap_px)
    n_cut = 0
    for ln in lines:
        got, ref = gaps._cut(labels, 1, ln, tol, gap_px), _ref_cut(labels, 1, ln, tol, gap_px)
        n_cut += bool(got)
        if got is None:
            u, v, t = gaps._band_pixels(labels, 1, ln, tol)
            assert len(t) < 2 or not np.any(np.diff(np.sort(t)) > gap_px)
            continue
        assert [(*p.point_px.tolist(), *p.direction_px.tolist(), p.t0, p.t1, p.n_points) for p in got] == ref
    assert n_cut > 0                                                # (the stray pixels make gaps)


def test_line_detections_from_arrays_equal_the_validating_constructor():
    spec = BevSpec()
    lines = [FittedLine(LandmarkType.LANE, np.array([100.0, 200.0]), np.array([0.6, -0.8]), -50.0, 80.0, score=0.5),
             FittedLine(LandmarkType.PARKING, np.array([300.0, 50.0]), np.array([1.0, 0.0]), -10.0, 10.0)]
    d = to_detections(lines, spec)
    ref = LineDetections(**{f: getattr(d, f) for f in LineDetections.__dataclass_fields__})
    for f in LineDetections.__dataclass_fields__:
        a, b = getattr(d, f), getattr(ref, f)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True), f
    with pytest.raises(TypeError):
        LineDetections.from_arrays(d.type, d.slope_px_per_px, d.intercept_px, d.lateral_m, d.heading_rad, d.center_m,
                                   d.extent_m, colour=[1, 2])

"""The filtering backend (paper §3.3): one Kalman filter (filterpy) per line landmark, associated,
gated by the inconsistency sigma, with an explicit track lifecycle.

Per frame (:meth:`LineTracker.step`):

1. ego motion since the last frame from odometry ``T_world_ego``; a frame *without* a pose coasts on
   the last known per-frame motion with ``no_odometry_noise_scale`` times the process noise; a time
   gap over ``max_gap_s`` (missing frames) or a backwards timestamp **resets** the backend;
2. predict every track (EKF-style, :func:`~linemark.backend.kalman.predict_state`);
3. associate detections of a type to tracks of that type by sigma, gated (``gate_sigma``);
4. a matched detection with ``sigma <= sigma_threshold`` updates its track (accepted), otherwise it is
   rejected, the track coasts and the detection starts a tentative *challenger* track (so a landmark that
   really moved, e.g. a boundary line when the nearest parked car changes, is taken over after
   ``confirm_hits`` frames); unmatched detections start tentative tracks; detections with non-finite
   values (NaN from upstream) are ignored (rejected, sigma NaN);
5. lifecycle: tentative -> confirmed after ``confirm_hits`` updates (at once on the first frame after a
   reset: there is no history to be inconsistent with); a track dies after ``max_misses`` frames without
   an accepted update (a tentative one at its first miss);
   Given the frame's parked cars and the boundary rule (the pipeline passes both), the stationary-vehicle
   boundary line is not tracked as a line: :class:`~linemark.backend.cars.ParkedCarFilter` filters the
   cars and the published boundary lines are the rule applied to the filtered cars; a raw boundary
   line's sigma is taken against the published line of its side (``boundary_sigma_threshold``);
6. published (the filtered lines): confirmed tracks updated this frame or coasting for at most
   ``publish_coast_frames`` frames (unless an updated track of the same type lies within the gate of
   it: the same landmark, taken over), with the filter's posterior line, clipped to the BEV (a coasting
   track sliding out of view is not published once less than ``min_published_length_m`` is inside).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from linemark.backend.association import assign
from linemark.backend.cars import ParkedCarFilter
from linemark.backend.config import BackendConfig
from linemark.backend.grid import pull_to_grid
from linemark.backend.kalman import (
    choose_axis,
    inconsistency,
    inconsistency_f,
    measurement_f,
    motion_2d,
    predict_states,
    switch_axis,
)
from linemark.fitting.lines import detections_from_lines
from linemark.geometry.bev import BevSpec
from linemark.geometry.transforms import inv_T
from linemark.landmarks import LandmarkType
from linemark.structures import LineDetections

TENTATIVE, CONFIRMED = "tentative", "confirmed"
_EYE4 = np.eye(4)


@dataclass
class Track:
    """One tracked line landmark (mutable: owned by the tracker)."""

    track_id: int
    type: LandmarkType
    axis: str
    kf: KalmanFilter
    extent_m: np.ndarray                 # (2, 2) ego endpoints of the last visible extent
    hits: int = 1
    misses: int = 0
    age: int = 1
    status: str = TENTATIVE
    score: float = 1.0
    sigma: float = float("nan")          # sigma of this frame's matched detection
    accepted: bool = True                # this frame's matched detection updated the track
    history: list[str] = field(default_factory=list)   # lifecycle events, for tests and logs


@dataclass(frozen=True)
class BackendOutput:
    """``raw``: the input detections with ``sigma``, ``track_id``, ``accepted`` filled in;
    ``filtered``: the published tracks (posterior lines); ``events``: lifecycle events of this frame."""

    raw: LineDetections
    filtered: LineDetections
    events: tuple[str, ...] = ()


class LineTracker:
    """Stateful filtering backend over a sequence; :meth:`reset` forgets everything."""

    def __init__(self, spec: BevSpec, config: BackendConfig | None = None) -> None:
        self.spec = spec
        self.config = c = config or BackendConfig()
        self._R = np.diag([c.meas_std_center_px, c.meas_std_center_px, c.meas_std_intercept_px, c.meas_std_slope]) ** 2
        self._Q = np.diag([c.proc_std_center_px, c.proc_std_center_px, c.proc_std_intercept_px, c.proc_std_slope]) ** 2
        self._lambdas = (c.lambda_center, c.lambda_intercept, c.lambda_slope)
        self._zcache: dict[tuple[int, str], np.ndarray] | None = None
        self.reset()

    def reset(self, keep_ids: bool = False) -> None:
        """Drop all tracks and the motion history (``keep_ids``: track ids keep counting, as on a gap)."""
        self.tracks: list[Track] = []
        if not keep_ids:
            self._next_id = 1
        self.cars = ParkedCarFilter(self.config)
        self._side_ids: dict[int, int] = {}         # boundary side (+1 left, -1 right) -> its id while seen
        self._T_world_ref: np.ndarray | None = None    # pose the track states are expressed in
        self._t_prev: float | None = None
        self._last_motion = np.eye(4)                  # T_curr_prev of the last frame with odometry
        self._fresh = True                             # first frame after a reset

    # ------------------------------------------------------------------ motion
    def _motion(self, T_world_ego: np.ndarray | None, timestamp_s: float, events: list[str]) -> tuple[np.ndarray, float]:
        """-> (T_curr_prev, process-noise scale) for this frame; resets on gaps."""
        dt = self.config.reference_dt_s if self._t_prev is None else timestamp_s - self._t_prev
        if self._t_prev is not None and (not np.isfinite(dt) or dt < 0 or dt > self.config.max_gap_s):
            events.append(f"reset: time gap {dt:.3f} s")
            self.reset(keep_ids=True)
            dt = self.config.reference_dt_s
        self._t_prev = timestamp_s
        scale = max(dt, 1e-3) / self.config.reference_dt_s
        pose_ok = T_world_ego is not None and bool(np.isfinite(T_world_ego).all())
        if self._T_world_ref is None:
            self._T_world_ref = np.asarray(T_world_ego, np.float64) if pose_ok else None
            return np.eye(4), scale
        if pose_ok:
            T_curr_prev = inv_T(np.asarray(T_world_ego, np.float64)) @ self._T_world_ref
            self._T_world_ref = np.asarray(T_world_ego, np.float64)
            self._last_motion = T_curr_prev
            return T_curr_prev, scale
        events.append("no odometry: coasting on the last motion")
        self._T_world_ref = self._T_world_ref @ inv_T(self._last_motion)
        return self._last_motion, scale * self.config.no_odometry_noise_scale

    # ------------------------------------------------------------------ step
    def step(self, detections: LineDetections, T_world_ego: np.ndarray | None, timestamp_s: float,
             cars_m: np.ndarray | None = None, boundary_rule=None, cars_var_m2: np.ndarray | None = None) -> BackendOutput:
        """Filter one frame's raw detections (ego frame of this frame) -> :class:`BackendOutput`.

        ``cars_m`` (K, 2) ego m: the frame's parked cars (``cars_var_m2`` (K,) m^2: their measurement variances,
        :func:`~linemark.fitting.boundary.parked_cars`; None: the car filter's own model), and ``boundary_rule`` (cars (K, 2)[, their
        variances (K,) m^2] -> :class:`LineDetections` of boundary lines): with both (and
        ``boundary_from_cars``), the boundary lines come from the filtered cars (see the module doc)."""
        events: list[str] = []
        T_cp, qscale = self._motion(T_world_ego, timestamp_s, events)
        psi, t_m = motion_2d(T_cp)
        self._predict_tracks(psi, t_m, T_cp, qscale)
        car_mode = cars_m is not None and boundary_rule is not None and self.config.boundary_from_cars
        car_lines = None
        if car_mode:
            self.cars.predict(T_cp, qscale)
            xy = self.cars.update(cars_m, cars_var_m2)
            c = self.config
            car_lines = (boundary_rule(xy, self.cars.out_var + c.car_weight_floor_m ** 2) if c.boundary_weighted
                         else boundary_rule(xy))
        n = len(detections)
        sigma = np.full(n, np.nan)
        track_id = np.full(n, -1, np.int32)
        accepted = np.zeros(n, bool)
        valid = np.isfinite(detections.heading_rad) & np.isfinite(detections.center_m).all(axis=1) \
            & np.isfinite(detections.extent_m.reshape(n, 4)).all(axis=1)
        matched_tracks: set[int] = set()
        challengers: list[int] = []
        updates: list[tuple[Track, int]] = []
        self._zcache = {}            # measurements of this frame's detections per axis (see _z)
        lam = self._lambdas
        det_type, det_valid = detections.type.tolist(), valid.tolist()
        trk_type = [int(tr.type) for tr in self.tracks]
        boundary = int(LandmarkType.VEHICLE_BOUNDARY)
        for t in sorted({k for k, ok in zip(det_type, det_valid, strict=True) if ok and not (car_mode and k == boundary)}):
            det_idx = [i for i, (k, ok) in enumerate(zip(det_type, det_valid, strict=True)) if ok and k == t]
            trk_idx = [i for i, k in enumerate(trk_type) if k == t]
            cost = np.empty((len(trk_idx), len(det_idx)))
            for r, i in enumerate(trk_idx):
                tr = self.tracks[i]
                th, b = float(tr.kf.x[2, 0]), float(tr.kf.x[3, 0])
                for k, d in enumerate(det_idx):
                    zp, zq, zth, zb = self._z(detections, d, tr.axis)
                    cost[r, k] = inconsistency_f(zp, zq, zth, zb, th, b, lam)
            a = assign(cost, self.config.gate_sigma)
            sig_thr = self.config.sigma_threshold_for(t)
            for ti, di in a.pairs.tolist():
                tr, d = self.tracks[trk_idx[ti]], det_idx[di]
                matched_tracks.add(id(tr))
                s = float(cost[ti, di])
                sigma[d], track_id[d] = s, tr.track_id
                tr.sigma = s
                if s <= sig_thr:
                    self._accept(tr, detections, d)
                    updates.append((tr, d))
                    accepted[d] = True
                else:
                    tr.accepted = False
                    tr.misses += 1
                    events.append(f"track {tr.track_id}: rejected detection, sigma {s:.1f}")
                    challengers.append(d)
            for di in a.unmatched_detections.tolist():
                d = det_idx[di]
                tr = self._birth(detections, d)
                track_id[d], accepted[d] = tr.track_id, True
                matched_tracks.add(id(tr))
                events.append(f"track {tr.track_id}: born ({LandmarkType(t).slug})")
            for d in challengers:   # a rejected detection starts a tentative challenger (not published yet)
                tr = self._birth(detections, d, challenger=True)
                matched_tracks.add(id(tr))
                events.append(f"track {tr.track_id}: born as challenger ({LandmarkType(t).slug})")
            challengers = []
        # the Kalman updates of the accepted detections (independent per track, so all at once, after the
        # association: no track's state is read again before the lifecycle)
        self._update_tracks(updates, detections)
        for tr in self.tracks:
            if id(tr) not in matched_tracks:
                tr.misses += 1
                tr.sigma, tr.accepted = float("nan"), False
        self._zcache = None
        self._lifecycle(events)
        self._fresh = False
        published = self.published()
        if car_mode:
            published = self._with_car_lines(published, car_lines, detections, valid, sigma, track_id, accepted, events)
        raw = _with_fields(detections, sigma=sigma, track_id=track_id, accepted=accepted)
        return BackendOutput(raw, published, tuple(events))

    def _with_car_lines(self, published: LineDetections, car_lines: LineDetections, det: LineDetections,
                        valid: np.ndarray, sigma: np.ndarray, track_id: np.ndarray, accepted: np.ndarray,
                        events: list[str]) -> LineDetections:
        """Publish the boundary lines drawn through the filtered cars (one id per side while the side has
        a line); fill in the raw boundary lines' sigma against the published line of their side."""
        boundary = int(LandmarkType.VEHICLE_BOUNDARY)
        centres, headings = car_lines.center_m.tolist(), car_lines.heading_rad.tolist()
        sides = [1 if y > 0 else -1 for _, y in centres]
        for side in (1, -1):
            if side not in sides and side in self._side_ids:
                events.append(f"track {self._side_ids.pop(side)}: died (no parked car on its side)")
        ids = []
        for side in sides:
            if side not in self._side_ids:
                self._side_ids[side] = self._next_id
                self._next_id += 1
                events.append(f"track {self._side_ids[side]}: born (vehicle_boundary, from cars)")
            ids.append(self._side_ids[side])
        pub_sigma = np.full(len(car_lines), np.nan)
        thr = self.config.sigma_threshold_for(boundary)
        m = self.spec.m_per_px
        for i in ((det.type == boundary) & valid).nonzero()[0].tolist():
            cx, cy = det.center_m[i].tolist()
            side = 1 if cy > 0 else -1
            if side not in sides:
                continue
            k = sides.index(side)
            x = measurement_f(*centres[k], headings[k], "v", m)
            z = measurement_f(cx, cy, float(det.heading_rad[i]), "v", m)
            s = inconsistency_f(*z, x[2], x[3], self._lambdas)
            sigma[i], track_id[i], accepted[i] = s, ids[k], s <= thr
            pub_sigma[k] = s
            if s > thr:
                events.append(f"track {ids[k]}: raw boundary line inconsistent with the filtered cars, sigma {s:.1f}")
        if not len(car_lines):
            return published
        car_lines = _with_fields(car_lines, sigma=pub_sigma, track_id=np.array(ids, np.int32),
                                 accepted=np.ones(len(car_lines), bool))
        return LineDetections.concat([published, car_lines]) if len(published) else car_lines

    # ------------------------------------------------------------------ helpers
    def _z(self, det: LineDetections, i: int, axis: str) -> tuple[float, float, float, float]:
        """The state-space measurement (:func:`measurement`) of detection ``i`` for ``axis``, as a tuple
        (cached for this frame)."""
        cache = self._zcache
        key = (int(i), axis)
        if cache is not None and key in cache:
            return cache[key]
        (cx, cy), h = det.center_m[i].tolist(), float(det.heading_rad[i])
        z = measurement_f(cx, cy, h, axis, self.spec.m_per_px)
        if cache is not None:
            cache[key] = z
        return z

    def _predict_tracks(self, psi: float, t_m: np.ndarray, T_cp: np.ndarray, qscale: float) -> None:
        """EKF prediction of every track (:func:`predict_states`: all tracks in one vectorised pass, the
        same equations as :func:`predict_state` per track): ``x' = f(x)``, ``P' = F P F^T + Q * qscale``,
        a track whose slope passed 45 deg switches axis; P symmetrised; ``x_prior`` / ``P_prior`` kept."""
        trs = self.tracks
        if not trs:
            return
        X = np.concatenate([tr.kf.x for tr in trs], axis=1).T          # (N, 4)
        P = np.array([tr.kf.P for tr in trs])
        X2, F = predict_states(X, psi, t_m, [tr.axis == "u" for tr in trs], self.spec.m_per_px,
                               [tr.type == LandmarkType.VEHICLE_BOUNDARY for tr in trs])
        P2 = F @ P @ F.transpose(0, 2, 1) + self._Q * qscale
        # a line that turned past 45 deg uses the other parametrisation
        for i in [i for i, b in enumerate(X2[:, 3].tolist()) if abs(b) > 1.0]:
            X2[i], P2[i], trs[i].axis = switch_axis(X2[i], P2[i], trs[i].axis)
        P2 = 0.5 * (P2 + P2.transpose(0, 2, 1))
        Xc, Pc = X2[:, :, None], P2.copy()
        Xp = Xc.copy()
        E = np.array([tr.extent_m for tr in trs]) @ T_cp[:2, :2].T + T_cp[:2, 3]
        for i, tr in enumerate(trs):
            kf = tr.kf
            kf.x, kf.P = Xc[i], P2[i]
            kf.x_prior, kf.P_prior = Xp[i], Pc[i]
            tr.extent_m = E[i]
            tr.age += 1

    def _accept(self, tr: Track, det: LineDetections, i: int) -> None:
        """Bookkeeping of an accepted detection (the state update is :meth:`_update_tracks`)."""
        tr.extent_m = det.extent_m[i].copy()
        tr.hits += 1
        tr.misses = 0
        tr.accepted = True
        tr.score = float(det.score[i])

    def _update_tracks(self, updates: list[tuple[Track, int]], det: LineDetections) -> None:
        """Kalman update of each (track, detection) pair: the predicted centre is first re-anchored on the
        predicted line next to the measured centre (:func:`anchor_center`: the along-line position of the
        centre is not a landmark property), then filterpy's linear update with H = I
        (:func:`kf_update_batch`), then P is symmetrised."""
        if not updates:
            return
        zs, xs = [], []
        for tr, d in updates:
            z = self._z(det, d, tr.axis)
            zs.append(z)
            th, b = tr.kf.x[2:, 0].tolist()
            nn = math.hypot(1.0, b)
            t = (z[0] + (z[1] - th) * b) / (nn * nn)     # anchor_center(z, x)
            xs.append((t, th + t * b, th, b))
        filters = [tr.kf for tr, _ in updates]
        for kf, x in zip(filters, np.array(xs).reshape(-1, 4, 1), strict=True):
            kf.x = x
        if self.config.meas_ref_length_m > 0:       # each detection's own measurement noise (its length)
            e = det.extent_m[[d for _, d in updates]]                      # (M, 2, 2)
            for kf, R in zip(filters, self._R * self._length_factor(np.hypot(*(e[:, 1] - e[:, 0]).T))[:, None, None],
                             strict=True):
                kf.R = R
        P = kf_update_batch(filters, np.array(zs))
        P = 0.5 * (P + P.transpose(0, 2, 1))
        for kf, Pk in zip(filters, P, strict=True):
            kf.P = Pk

    def _grid_states(self, pub: list[Track]) -> dict[int, tuple[float, float, float, float]]:
        """The lot's grid as a prior on the published painted lines' slopes (:func:`~linemark.backend.grid.pull_to_grid`):
        the supports are the confirmed painted tracks updated this frame, the targets the published painted ones
        -> {id(track): its pulled state (4-tuple)} for those pulled. The tracks' own states are not changed: the
        association and sigma see the lines as measured (a pulled state compared with a fragment's biased fit
        at the ego row would reject it), only the published line takes the grid."""
        c = self.config
        trs = [tr for tr in self.tracks if tr.type != LandmarkType.VEHICLE_BOUNDARY]
        if c.grid_std_deg <= 0 or len(trs) < 2:
            return {}
        want = {id(tr) for tr in pub}
        target = [id(tr) in want for tr in trs]
        if not any(target):
            return {}
        X2, pulled = pull_to_grid(np.concatenate([tr.kf.x for tr in trs], axis=1).T, [float(tr.kf.P[3, 3]) for tr in trs],
                                  [tr.axis == "u" for tr in trs], [tr.status == CONFIRMED and tr.misses == 0 for tr in trs],
                                  target, c.grid_tolerance_deg, c.grid_std_deg, c.grid_min_agreement)
        return {id(tr): x for tr, x, p in zip(trs, X2, pulled, strict=True) if p}

    def _length_factor(self, length_m: np.ndarray) -> np.ndarray:
        """(M,) the factor of the measurement covariance of detections with visible lengths ``length_m`` (M,) m:
        ``(meas_ref_length_m / L) ** meas_length_power`` below the reference, 1 at or above it (and for L = 0)."""
        ref = self.config.meas_ref_length_m
        L = np.asarray(length_m, np.float64)
        short = (L > 0) & (L < ref)
        return np.where(short, (ref / np.where(short, L, ref)) ** self.config.meas_length_power, 1.0)

    def _meas_R(self, det: LineDetections, i: int) -> np.ndarray:
        """(4, 4) the measurement covariance of detection ``i`` (:meth:`_length_factor` of its visible length)."""
        if self.config.meas_ref_length_m <= 0:
            return self._R.copy()
        (x0, y0), (x1, y1) = det.extent_m[i].tolist()
        return self._R * float(self._length_factor(np.array([math.hypot(x1 - x0, y1 - y0)]))[0])

    def _birth(self, det: LineDetections, i: int, challenger: bool = False) -> Track:
        axis = choose_axis(float(det.heading_rad[i]))
        kf = KalmanFilter(dim_x=4, dim_z=4)
        kf.x = np.array(self._z(det, i, axis)).reshape(4, 1)
        kf.F = np.eye(4)
        kf.H = np.eye(4)
        kf.R = self._meas_R(det, i)       # a track born from a short piece of paint is as uncertain as that piece
        kf.P = kf.R.copy()
        kf.Q = self._Q.copy()
        tr = Track(self._next_id, LandmarkType(int(det.type[i])), axis, kf, det.extent_m[i].copy(),
                   score=float(det.score[i]))
        if (self._fresh and not challenger) or self.config.confirm_hits_for(tr.type) <= 1:
            tr.status = CONFIRMED
        self._next_id += 1
        self.tracks.append(tr)
        return tr

    def _lifecycle(self, events: list[str]) -> None:
        alive = []
        # a track whose state became non-finite dies (x and P of all tracks checked at once)
        finite = np.isfinite(np.array([tr.kf.x for tr in self.tracks]).reshape(-1, 4).sum(axis=1)
                             + np.array([tr.kf.P for tr in self.tracks]).reshape(-1, 16).sum(axis=1)).tolist()
        for tr, ok in zip(self.tracks, finite, strict=True):
            if tr.status == TENTATIVE and tr.hits >= self.config.confirm_hits_for(tr.type):
                tr.status = CONFIRMED
                events.append(f"track {tr.track_id}: confirmed")
            dead = tr.misses > self.config.max_misses or (tr.status == TENTATIVE and tr.misses > 0)
            dead |= not ok
            if dead:
                events.append(f"track {tr.track_id}: died")
            else:
                alive.append(tr)
        self.tracks = alive

    def published(self) -> LineDetections:
        """The filtered lines: confirmed tracks within ``publish_coast_frames`` of their last update, painted ones
        with the lot's grid as a prior on their slopes (:meth:`_grid_states`)."""
        pub = [tr for tr in self.tracks
               if tr.status == CONFIRMED and tr.misses <= self.config.publish_coast_frames_for(tr.type)]
        # a coasting track is not published next to an updated track of its type that it overlaps
        # (a challenger that took over its detections): that would be the same landmark twice
        live = [tr for tr in pub if tr.misses == 0]
        pub = [tr for tr in pub if tr.misses == 0 or not any(
            o.type == tr.type and inconsistency(o.kf.x.reshape(4) if o.axis == tr.axis else switch_axis(
                o.kf.x.reshape(4), o.kf.P, o.axis)[0], tr.kf.x.reshape(4), self._lambdas) <= self.config.gate_sigma
            for o in live)]
        h, w = self.spec.shape
        eu, ev, m = self.spec.ego_u, self.spec.ego_v, self.spec.m_per_px
        kept, points, dirs, extents = [], [], [], []
        grid = self._grid_states(pub)
        for tr in pub:
            # the posterior line (state_to_line, in scalar math), or its state pulled to the lot's grid
            g = grid.get(id(tr))
            cp, cq, th, b = tr.kf.x[:, 0].tolist() if g is None else g
            nn = math.hypot(1.0, b)
            t = (cp + (cq - th) * b) / (nn * nn)                # anchor_center(x, x): the centre's foot
            if tr.axis == "v":
                pu, pv, du, dv = th + t * b + eu, t + ev, -b, -1.0
            else:
                pu, pv, du, dv = t + eu, th + t * b + ev, 1.0, b
            nd = math.sqrt(du * du + dv * dv)
            du, dv = du / nd, dv / nd
            # the extent's ends in BEV px (ego_to_bev_px), projected on the line
            (x0, y0), (x1, y1) = tr.extent_m.tolist()
            ta = (eu - y0 / m - pu) * du + (ev - x0 / m - pv) * dv
            tb = (eu - y1 / m - pu) * du + (ev - x1 / m - pv) * dv
            # only the part inside the BEV is a visible landmark (a coasting track slides out of view)
            t0, t1 = _clip_to_rect((pu, pv), (du, dv), min(ta, tb), max(ta, tb), w, h)
            if (t1 - t0) * m < self.config.min_published_length_m:
                continue
            kept.append(tr)
            points.append((pu, pv))
            dirs.append((du, dv))
            extents.append((t0, t1))
        if not kept:
            return LineDetections.empty()
        return detections_from_lines(
            [int(tr.type) for tr in kept], points, dirs, extents, self.spec, score=[tr.score for tr in kept],
            sigma=[tr.sigma for tr in kept], track_id=[tr.track_id for tr in kept], accepted=[tr.accepted for tr in kept])


def _clip_to_rect(p: np.ndarray, d: np.ndarray, t0: float, t1: float, w: int, h: int) -> tuple[float, float]:
    """Clip the segment p + t d, t in [t0, t1], to the BEV pixel rectangle [-0.5, w-0.5] x [-0.5, h-0.5]
    (Liang-Barsky); an empty result has t1 <= t0."""
    for k, hi in ((0, w - 0.5), (1, h - 0.5)):
        if abs(d[k]) < 1e-12:
            if not -0.5 <= p[k] <= hi:
                return 0.0, 0.0
            continue
        a, b = (-0.5 - p[k]) / d[k], (hi - p[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    return t0, t1


def kf_update_batch(filters: list[KalmanFilter], z: np.ndarray) -> np.ndarray:
    """``kf.update(z[i])`` for each filterpy :class:`~filterpy.kalman.KalmanFilter` ``filters[i]`` of this
    model (``H = I``, ``dim_x = dim_z = 4``, as :meth:`LineTracker._birth` makes them), written out and stacked over the filters: filterpy's equations
    in filterpy's order (``y = z - H x``, ``S = H P H^T + R``, ``K = P H^T S^-1``, ``x += K y``, Joseph form
    ``P = (I - K H) P (I - K H)^T + K R K^T``) with the products by the identity ``H`` left out (they are
    exact), and the same attributes set (``y, S, SI, K, x, P, z, x_post, P_post``; the cached likelihoods
    reset). One stacked ``inv`` and matmul per equation instead of filterpy's dozen numpy calls per filter
    (its per-call overhead was most of the backend's time); the result equals ``kf.update`` (tested).
    Returns the posterior covariances stacked, (N, 4, 4)."""
    if not filters:
        return np.zeros((0, 4, 4))
    Z = np.asarray(z, np.float64).reshape(len(filters), 4, 1)
    X = np.array([kf.x for kf in filters]).reshape(len(filters), 4, 1)
    P = np.array([kf.P for kf in filters])
    R = np.array([kf.R for kf in filters])
    y = Z - X
    S = P + R
    SI = np.linalg.inv(S)
    K = P @ SI
    X = X + K @ y
    I_K = _EYE4 - K
    Kt = K.transpose(0, 2, 1)
    P = (I_K @ P) @ I_K.transpose(0, 2, 1) + (K @ R) @ Kt
    Zc, Xc, Pc = Z.copy(), X.copy(), P.copy()
    for i, kf in enumerate(filters):
        kf._log_likelihood = kf._likelihood = kf._mahalanobis = None
        kf.y, kf.S, kf.SI, kf.K = y[i], S[i], SI[i], K[i]
        kf.x, kf.P = X[i], P[i]
        kf.z, kf.x_post, kf.P_post = Zc[i], Xc[i], Pc[i]
    return P


def _with_fields(det: LineDetections, **fields: np.ndarray) -> LineDetections:
    """``det`` with some fields replaced by arrays already of the right dtype and length (a shallow copy:
    ``dataclasses.replace`` would re-validate every field, a noticeable part of the step on a handful of
    lines; ``copy.copy`` of the frozen dataclass costs more than filling a new one's fields)."""
    out = object.__new__(LineDetections)
    out.__dict__.update(det.__dict__, **fields)
    return out


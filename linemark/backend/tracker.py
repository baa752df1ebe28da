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
from linemark.backend.config import BackendConfig
from linemark.backend.kalman import (
    anchor_center,
    choose_axis,
    inconsistency,
    measurement,
    motion_2d,
    predict_state,
    state_to_line,
    switch_axis,
)
from linemark.fitting.lines import FittedLine, to_detections
from linemark.geometry.bev import BevSpec
from linemark.geometry.transforms import inv_T
from linemark.landmarks import LandmarkType
from linemark.structures import LineDetections

TENTATIVE, CONFIRMED = "tentative", "confirmed"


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
        self.reset()

    def reset(self, keep_ids: bool = False) -> None:
        """Drop all tracks and the motion history (``keep_ids``: track ids keep counting, as on a gap)."""
        self.tracks: list[Track] = []
        if not keep_ids:
            self._next_id = 1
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
        pose_ok = T_world_ego is not None and np.all(np.isfinite(T_world_ego))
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
    def step(self, detections: LineDetections, T_world_ego: np.ndarray | None, timestamp_s: float) -> BackendOutput:
        """Filter one frame's raw detections (ego frame of this frame) -> :class:`BackendOutput`."""
        events: list[str] = []
        T_cp, qscale = self._motion(T_world_ego, timestamp_s, events)
        psi, t_m = motion_2d(T_cp)
        for tr in self.tracks:
            self._predict(tr, psi, t_m, T_cp, qscale)
        n = len(detections)
        sigma = np.full(n, np.nan)
        track_id = np.full(n, -1, np.int32)
        accepted = np.zeros(n, bool)
        valid = np.isfinite(detections.heading_rad) & np.all(np.isfinite(detections.center_m), axis=1) \
            & np.all(np.isfinite(detections.extent_m.reshape(n, 4)), axis=1)
        matched_tracks: set[int] = set()
        challengers: list[int] = []
        for t in np.unique(detections.type[valid]) if n else []:
            det_idx = np.nonzero(valid & (detections.type == t))[0]
            trk_idx = [i for i, tr in enumerate(self.tracks) if int(tr.type) == int(t)]
            cost = np.array([[inconsistency(self._z(detections, d, self.tracks[i].axis), self.tracks[i].kf.x.reshape(4), self._lambdas)
                              for d in det_idx] for i in trk_idx]).reshape(len(trk_idx), len(det_idx))
            a = assign(cost, self.config.gate_sigma)
            for ti, di in a.pairs:
                tr, d = self.tracks[trk_idx[ti]], det_idx[di]
                matched_tracks.add(id(tr))
                s = float(cost[ti, di])
                sigma[d], track_id[d] = s, tr.track_id
                tr.sigma = s
                if s <= self.config.sigma_threshold:
                    self._update(tr, detections, d)
                    accepted[d] = True
                else:
                    tr.accepted = False
                    tr.misses += 1
                    events.append(f"track {tr.track_id}: rejected detection, sigma {s:.1f}")
                    challengers.append(d)
            for di in a.unmatched_detections:
                d = det_idx[di]
                tr = self._birth(detections, d)
                track_id[d], accepted[d] = tr.track_id, True
                matched_tracks.add(id(tr))
                events.append(f"track {tr.track_id}: born ({LandmarkType(int(t)).slug})")
            for d in challengers:   # a rejected detection starts a tentative challenger (not published yet)
                tr = self._birth(detections, d, challenger=True)
                matched_tracks.add(id(tr))
                events.append(f"track {tr.track_id}: born as challenger ({LandmarkType(int(t)).slug})")
            challengers = []
        for tr in self.tracks:
            if id(tr) not in matched_tracks:
                tr.misses += 1
                tr.sigma, tr.accepted = float("nan"), False
        self._lifecycle(events)
        self._fresh = False
        raw = LineDetections(**{**_fields(detections), "sigma": sigma, "track_id": track_id, "accepted": accepted})
        return BackendOutput(raw, self.published(), tuple(events))

    # ------------------------------------------------------------------ helpers
    def _z(self, det: LineDetections, i: int, axis: str) -> np.ndarray:
        return measurement(det.center_m[i], float(det.heading_rad[i]), axis, self.spec)

    def _predict(self, tr: Track, psi: float, t_m: np.ndarray, T_cp: np.ndarray, qscale: float) -> None:
        x, F = predict_state(tr.kf.x.reshape(4), psi, t_m, tr.axis, self.spec.m_per_px)
        P = F @ tr.kf.P @ F.T + self._Q * qscale
        if abs(x[3]) > 1.0:           # the line turned past 45 deg: use the other parametrisation
            x, P, tr.axis = switch_axis(x, P, tr.axis)
        tr.kf.x, tr.kf.P = x.reshape(4, 1), 0.5 * (P + P.T)
        tr.kf.x_prior, tr.kf.P_prior = tr.kf.x.copy(), tr.kf.P.copy()
        tr.extent_m = tr.extent_m @ T_cp[:2, :2].T + T_cp[:2, 3]
        tr.age += 1

    def _update(self, tr: Track, det: LineDetections, i: int) -> None:
        z = self._z(det, i, tr.axis)
        x = tr.kf.x.reshape(4).copy()
        x[:2] = anchor_center(z, x)      # along-line position of the centre is not a landmark property
        tr.kf.x = x.reshape(4, 1)
        tr.kf.update(z)
        tr.kf.P = 0.5 * (tr.kf.P + tr.kf.P.T)
        tr.extent_m = det.extent_m[i].copy()
        tr.hits += 1
        tr.misses = 0
        tr.accepted = True
        tr.score = float(det.score[i])

    def _birth(self, det: LineDetections, i: int, challenger: bool = False) -> Track:
        axis = choose_axis(float(det.heading_rad[i]))
        kf = KalmanFilter(dim_x=4, dim_z=4)
        kf.x = self._z(det, i, axis).reshape(4, 1)
        kf.F = np.eye(4)
        kf.H = np.eye(4)
        kf.R = self._R.copy()
        kf.P = self._R.copy()
        kf.Q = self._Q.copy()
        tr = Track(self._next_id, LandmarkType(int(det.type[i])), axis, kf, det.extent_m[i].copy(),
                   score=float(det.score[i]))
        if (self._fresh and not challenger) or self.config.confirm_hits <= 1:
            tr.status = CONFIRMED
        self._next_id += 1
        self.tracks.append(tr)
        return tr

    def _lifecycle(self, events: list[str]) -> None:
        alive = []
        for tr in self.tracks:
            if tr.status == TENTATIVE and tr.hits >= self.config.confirm_hits:
                tr.status = CONFIRMED
                events.append(f"track {tr.track_id}: confirmed")
            dead = tr.misses > self.config.max_misses or (tr.status == TENTATIVE and tr.misses > 0)
            dead |= not math.isfinite(float(tr.kf.x.sum()) + float(tr.kf.P.sum()))
            if dead:
                events.append(f"track {tr.track_id}: died")
            else:
                alive.append(tr)
        self.tracks = alive

    def published(self) -> LineDetections:
        """The filtered lines: confirmed tracks within ``publish_coast_frames`` of their last update."""
        pub = [tr for tr in self.tracks if tr.status == CONFIRMED and tr.misses <= self.config.publish_coast_frames]
        # a coasting track is not published next to an updated track of its type that it overlaps
        # (a challenger that took over its detections): that would be the same landmark twice
        live = [tr for tr in pub if tr.misses == 0]
        pub = [tr for tr in pub if tr.misses == 0 or not any(
            o.type == tr.type and inconsistency(o.kf.x.reshape(4) if o.axis == tr.axis else switch_axis(
                o.kf.x.reshape(4), o.kf.P, o.axis)[0], tr.kf.x.reshape(4), self._lambdas) <= self.config.gate_sigma
            for o in live)]
        lines, kept = [], []
        h, w = self.spec.shape
        for tr in pub:
            point, d = state_to_line(tr.kf.x.reshape(4), tr.axis, self.spec)
            ends_px = self.spec.ego_to_bev_px(tr.extent_m)
            t = (ends_px - point) @ d
            # only the part inside the BEV is a visible landmark (a coasting track slides out of view)
            t0, t1 = _clip_to_rect(point, d, float(t.min()), float(t.max()), w, h)
            if (t1 - t0) * self.spec.m_per_px < self.config.min_published_length_m:
                continue
            lines.append(FittedLine(tr.type, point, d, t0, t1, tr.hits, tr.score))
            kept.append(tr)
        pub = kept
        out = to_detections(lines, self.spec)
        if not pub:
            return out
        return LineDetections(**{**_fields(out), "sigma": np.array([tr.sigma for tr in pub]),
                                 "track_id": np.array([tr.track_id for tr in pub]),
                                 "accepted": np.array([tr.accepted for tr in pub])})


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


def _fields(det: LineDetections) -> dict:
    return {k: getattr(det, k) for k in det.__dataclass_fields__}

"""Parked cars as static ground points: the filter behind the stationary-vehicle boundary line.

The boundary line (``linemark/fitting/boundary.py``) is not a painted landmark: each frame it is the
line, parallel to the ego heading, through the nearest parked cars' key points. It jumps when the set
of nearest cars changes (a car enters the BEV, a nearer one appears, a detection drops out) and it turns
with the ego. A Kalman filter on the *line* must either smooth those jumps (lag: the filtered line sits
between two rows of cars for a few frames) or take them at once (no smoothing at all). What is static in
the world is each car, so the backend filters the cars instead:

1. every tracked car is a ground point in the ego frame of the last frame, carried into this frame by
   the odometry (``T_curr_prev``), its variance growing by ``car_proc_std_m`` ** 2 per reference interval;
2. this frame's cars (key points after multi-view association) are associated to the predicted ones,
   nearest first, within ``car_gate_m``; a matched car is updated (an isotropic Kalman update with
   measurement noise the car's variance from the fitting stage (by the cameras that saw it, growing with
   the distance: :func:`~linemark.fitting.boundary.parked_cars`), else ``car_meas_std_m`` growing
   linearly with the distance beyond ``car_noise_ref_m``: a weighted running mean that forgets slowly and
   trusts near and square-on views most); a second key point within
   ``car_merge_m`` of a car matched in this frame (another camera's view that multi-view association, at 25 cm, left
   apart) updates that car too if ``car_merge_views`` (off by default); an unmatched one starts a new
   track; a track without a measurement for more than ``car_max_misses`` frames dies;
3. the boundary line is the frame's rule (:func:`~linemark.fitting.boundary.boundary_from_cars`)
   applied to the *filtered* positions of the cars seen in this frame, so it changes rows exactly when
   the raw line does, without the key points' frame-to-frame noise. With ``boundary_weighted`` the
   row's lateral offset is the inverse-variance weighted mean of its cars (a car seen for the first
   time counts for less than one averaged over many frames) instead of their plain mean;
4. averaging removes only the independent part of a key point's error. A share of it is a bias of the car
   (and camera) that persists over the frames (about a third for the shipped network: ``docs/evaluation.md``,
   session 20). So with ``car_bias_share`` the variance a filtered car reports for those weights
   (:attr:`ParkedCarFilter.out_var`) is its filtered variance plus that share of its best measurement's
   variance (:attr:`ParkedCarFilter.bias_var`): a car seen often through poor key points does not come to
   outweigh one whose key points were precise (refined by its contact shadow, variance 0.12 m squared).
   Only with the measurement variances of a key-point noise model (``var_m2``); the filter's own model
   (``car_meas_std_m``, for exact or independently noisy key points) has no bias.

Positions are ego metres (x forward, y left); variances m^2.
"""

from __future__ import annotations

import numpy as np

from linemark.backend.config import BackendConfig
from linemark.fitting.boundary import keypoint_variance


class ParkedCarFilter:
    """Static-point filter over a sequence; :meth:`reset` forgets every car."""

    def __init__(self, config: BackendConfig | None = None) -> None:
        self.config = config or BackendConfig()
        self.reset()

    def reset(self) -> None:
        self.xy = np.zeros((0, 2))       # (N, 2) ego m of the last frame
        self.var = np.zeros(0)           # (N,) m^2
        self.misses = np.zeros(0, np.int64)
        self.hits = np.zeros(0, np.int64)
        self.bias_var = np.zeros(0)      # (N,) m^2: the persistent share of its best measurement's variance
        self.out_var = np.zeros(0)       # (K,) m^2: variance of each position the last update returned

    def __len__(self) -> int:
        return len(self.xy)

    def predict(self, T_curr_prev: np.ndarray, qscale: float = 1.0) -> None:
        """Carry the cars into the current ego frame (``T_curr_prev`` (4, 4): previous ego -> current)."""
        if len(self.xy):
            T = np.asarray(T_curr_prev, np.float64)
            self.xy = self.xy @ T[:2, :2].T + T[:2, 3]
            self.var = self.var + qscale * self.config.car_proc_std_m ** 2

    def update(self, cars_m: np.ndarray, var_m2: np.ndarray | None = None) -> np.ndarray:
        """This frame's cars (K, 2) ego m -> (K, 2) their filtered positions (same order; their variances
        in :attr:`out_var`); then the lifecycle (unseen tracks age, old ones die). ``var_m2`` (K,) m^2: each
        car's measurement variance (:func:`~linemark.fitting.boundary.parked_cars`: by the cameras that saw
        it); without it, ``car_meas_std_m`` growing linearly beyond ``car_noise_ref_m`` (key points farther
        away are worse: the fisheye IPM stretches a pixel with distance)."""
        z = np.asarray(cars_m, np.float64).reshape(-1, 2)
        c = self.config
        r2 = (keypoint_variance(z, c.car_meas_std_m, c.car_noise_ref_m) if var_m2 is None
              else np.asarray(var_m2, np.float64).reshape(len(z)))      # (read only)
        ti, zi = self._associate(z, c.car_gate_m)
        misses = self.misses + 1
        # (a bias share belongs to a measured key-point noise model; the filter's own model has none: exact or
        # independently noisy key points, ground truth and its noisy oracle)
        b2 = (c.car_bias_share or 0.0) * r2 if var_m2 is not None else np.zeros(len(z))
        if ti:    # one update per matched car (a car and a key point are in at most one pair)
            t, k = np.array(ti), np.array(zi)
            self._update_cars(t, z[k], r2[k])
            self.bias_var[t] = np.minimum(self.bias_var[t], b2[k])
            self.hits[t] += 1
            misses[t] = 0
        matched_z = set(zi)
        if c.car_merge_views and ti and len(z) > len(matched_z):
            # a second key point of a car already matched this frame (another camera's view of it that
            # multi-view association, at 25 cm, did not merge) updates that car instead of starting a new one
            tids = np.array(ti)
            for k in sorted(set(range(len(z))) - matched_z):
                dd = np.linalg.norm(self.xy[tids] - z[k], axis=1)
                j = int(np.argmin(dd))
                if dd[j] <= c.car_merge_m:
                    t = int(tids[j])
                    self._update_cars(tids[j: j + 1], z[k: k + 1], r2[k: k + 1])
                    self.bias_var[t] = min(self.bias_var[t], b2[k])
                    ti.append(t)
                    zi.append(k)
                    matched_z.add(k)
        out = z.copy()
        out_var = r2.copy()
        if ti:                        # every measurement of a car reports its final position of this frame
            t, k = np.array(ti), np.array(zi)
            out[k] = self.xy[t]
            out_var[k] = self.var[t] + self.bias_var[t]
        self.out_var = out_var
        new = np.ones(len(z), bool)
        new[zi] = False
        n_new = len(z) - len(zi)            # (zi: distinct)
        keep = misses <= c.car_max_misses
        self.xy = np.concatenate([self.xy[keep], z[new]])
        self.var = np.concatenate([self.var[keep], r2[new]])
        self.bias_var = np.concatenate([self.bias_var[keep], b2[new]])
        self.misses = np.concatenate([misses[keep], np.zeros(n_new, np.int64)])
        self.hits = np.concatenate([self.hits[keep], np.ones(n_new, np.int64)])
        return out

    def _associate(self, z: np.ndarray, gate_m: float) -> tuple[list[int], list[int]]:
        """Greedy nearest-first association of this frame's cars ``z`` (K, 2) ego m to the predicted ones,
        within ``gate_m`` -> (track indices, car indices) of the pairs, nearest first (a track and a car are
        in at most one pair). Only the pairs within the gate are sorted (by distance, ties in row-major
        order): a frame has a few dozen of them among about a thousand track-car distances."""
        ti: list[int] = []
        zi: list[int] = []
        if not len(self.xy) or not len(z):
            return ti, zi
        dx = self.xy[:, :1] - z[:, 0]
        dy = self.xy[:, 1:] - z[:, 1]
        d = np.sqrt(dx * dx + dy * dy).ravel()          # (N K,) = np.linalg.norm of the differences
        cand = (d <= gate_m).nonzero()[0]
        cand = cand[d[cand].argsort(kind="stable")]
        used_t, used_z = set(), set()
        for t, k in zip(*(a.tolist() for a in np.divmod(cand, len(z))), strict=True):
            if t in used_t or k in used_z:
                continue
            used_t.add(t)
            used_z.add(k)
            ti.append(t)
            zi.append(k)
        return ti, zi

    def _update_cars(self, t: np.ndarray, z: np.ndarray, r2: np.ndarray) -> None:
        """Isotropic Kalman update of the cars ``t`` (M,) (distinct) by the measurements ``z`` (M, 2) ego m of
        variances ``r2`` (M,) m^2."""
        var = self.var[t]
        k = var / (var + r2)
        xy = self.xy[t]
        self.xy[t] = xy + k[:, None] * (z - xy)
        self.var[t] = var * (1.0 - k)

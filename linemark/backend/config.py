"""Typed configuration of the filtering backend (paper §3.3), with documented defaults.

Units: the line state lives in BEV pixels of the pipeline's :class:`~linemark.geometry.bev.BevSpec`
(centre in px, intercept in px, slope in px/px), as in the paper, so the inconsistency
``sigma = l1 * ||c - c~|| + l2 * |theta - theta~| + l3 * |beta - beta~|`` is in pixels
(0.03 m each at the default BEV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from linemark.errors import ConfigError
from linemark.landmarks import LandmarkType


@dataclass(frozen=True)
class BackendConfig:
    """Parameters of :class:`linemark.backend.tracker.LineTracker`."""

    lambda_center: float = 1.0          # l1 (paper: 1.0)
    lambda_intercept: float = 1.0       # l2
    lambda_slope: float = 1.0           # l3
    sigma_threshold: float = 8.0        # px: a matched detection with a larger sigma is rejected
    gate_sigma: float = 30.0            # px: pairs above this are never associated (-> new track)
    meas_std_center_px: float = 4.0     # measurement noise (std) of the centre (across the line)
    meas_std_intercept_px: float = 2.0
    meas_std_slope: float = 0.02
    # a detection shorter than this (m of visible extent) is a noisier measurement: its measurement variances are
    # multiplied by (meas_ref_length_m / length) ** meas_length_power (0: every detection has the variances above)
    meas_ref_length_m: float = 32.0
    meas_length_power: float = 2.0
    proc_std_center_px: float = 0.7     # process noise (std) per reference frame interval
    proc_std_intercept_px: float = 0.35
    proc_std_slope: float = 0.004
    reference_dt_s: float = 0.1         # process noise is given per this interval and scaled by dt
    no_odometry_noise_scale: float = 25.0   # process variance multiplier when a frame has no pose
    max_gap_s: float = 1.0              # a larger time gap (missing frames) resets the backend
    confirm_hits: int = 2               # updates before a track is confirmed and published
    max_misses: int = 8                 # frames without an accepted update before a track dies
    publish_coast_frames: int = 3       # confirmed tracks are published this many frames coasting
    min_published_length_m: float = 1.0  # published lines are clipped to the BEV; shorter ones are not published
    # the virtual stationary-vehicle boundary line is re-derived every frame from the nearest parked cars, so
    # it jumps when they change (a car enters or leaves the BEV, a nearer one appears) and vanishes with them:
    # a challenger takes over after this many updates, and a track without a detection is not published
    # for longer than this many frames (the painted-line values above apply to every other type)
    boundary_confirm_hits: int = 1
    boundary_publish_coast_frames: int = 0
    boundary_sigma_threshold: float = 12.0  # px: its key points are noisier than painted lines (see docs)
    # given the frame's parked cars (the pipeline does), the boundary line is not tracked as a line: the
    # cars are filtered as static ground points and the line is drawn through their filtered positions
    # (linemark/backend/cars.py); the three boundary_* line-track fields above then apply to nothing
    boundary_from_cars: bool = True
    car_meas_std_m: float = 0.30        # key-point noise (std) of one car in one frame (0.15-0.6 m by gt-noisy)
    car_noise_ref_m: float = 4.0        # ... at up to this distance from the ego centre; growing linearly beyond
    car_proc_std_m: float = 0.02        # its growth per reference interval (odometry drift)
    car_gate_m: float = 1.5             # a measured car farther than this from every tracked one is new
    car_max_misses: int = 5             # frames a car is kept without a measurement
    car_merge_views: bool = False       # a second unmatched key point near a matched car updates it ...
    car_merge_m: float = 0.8            # ... within this distance (two views of one car; cars in a row are 2.5 m apart)
    boundary_weighted: bool = True      # the row's lateral offset: inverse-variance weighted mean of its filtered cars,
    car_weight_floor_m: float = 0.10    # ... each variance floored by this std squared (odometry drift: an old car is
                                        # not exact however often it was seen)
    # the share of a key point's variance that is a bias of its car (it persists over the frames, so averaging
    # does not remove it): a filtered car's variance for the row's weights keeps this share of its best
    # measurement's (0: none; see linemark/backend/cars.py). A property of the perception's key points: None takes
    # the perception's measured share (the model's sidecar, python -m linemark.eval.keypoints --write-sidecar;
    # docs/backend.md), 0 without one
    car_bias_share: float | None = None
    # the lot's grid as a prior on the painted lines' slopes (linemark/backend/grid.py): a painted track within
    # grid_tolerance_deg of the grid the frame's other updated tracks define is pulled to it, as by a measurement
    # of its slope with this std (deg: how far real paint deviates from its grid); 0 turns the prior off.
    # No grid without grid_min_agreement (the supports' mean resultant length of 4 x their angles, in [0, 1])
    grid_std_deg: float = 0.5
    grid_tolerance_deg: float = 5.0
    grid_min_agreement: float = 0.9

    def __post_init__(self) -> None:
        for name in ("lambda_center", "lambda_intercept", "lambda_slope"):
            if getattr(self, name) < 0:
                raise ConfigError(f"backend config: field '{name}' must be >= 0, got {getattr(self, name)}")
        for name in ("sigma_threshold", "boundary_sigma_threshold", "gate_sigma", "meas_std_center_px", "meas_std_intercept_px",
                     "meas_std_slope", "proc_std_center_px", "proc_std_intercept_px", "proc_std_slope",
                     "reference_dt_s", "max_gap_s", "no_odometry_noise_scale", "car_meas_std_m", "car_proc_std_m", "car_noise_ref_m", "car_merge_m",
                     "car_gate_m", "car_weight_floor_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"backend config: field '{name}' must be > 0, got {getattr(self, name)}")
        for name in ("sigma_threshold", "boundary_sigma_threshold"):
            if self.gate_sigma < getattr(self, name):
                raise ConfigError(f"backend config: field 'gate_sigma' ({self.gate_sigma}) must be >= '{name}' "
                                  f"({getattr(self, name)})")
        if self.confirm_hits < 1 or self.max_misses < 0 or self.publish_coast_frames < 0:
            raise ConfigError("backend config: fields 'confirm_hits' >= 1, 'max_misses' >= 0, 'publish_coast_frames' >= 0")
        if self.car_bias_share is not None and not 0.0 <= self.car_bias_share <= 1.0:
            raise ConfigError(f"backend config: field 'car_bias_share' must lie in [0, 1], got {self.car_bias_share}")
        for name in ("meas_ref_length_m", "meas_length_power"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"backend config: field '{name}' must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.grid_std_deg) and self.grid_std_deg >= 0):
            raise ConfigError(f"backend config: field 'grid_std_deg' must be a finite number >= 0, got {self.grid_std_deg}")
        if not 0 < self.grid_tolerance_deg < 45:
            raise ConfigError(f"backend config: field 'grid_tolerance_deg' must lie in (0, 45), got {self.grid_tolerance_deg}")
        if not 0 <= self.grid_min_agreement <= 1:
            raise ConfigError(f"backend config: field 'grid_min_agreement' must lie in [0, 1], got {self.grid_min_agreement}")
        if self.car_max_misses < 0:
            raise ConfigError(f"backend config: field 'car_max_misses' must be >= 0, got {self.car_max_misses}")
        if self.boundary_confirm_hits < 1 or self.boundary_publish_coast_frames < 0:
            raise ConfigError("backend config: fields 'boundary_confirm_hits' >= 1, 'boundary_publish_coast_frames' >= 0")

    def sigma_threshold_for(self, landmark_type: int) -> float:
        """px: a matched detection of ``landmark_type`` with a larger sigma is rejected."""
        return (self.boundary_sigma_threshold if landmark_type == LandmarkType.VEHICLE_BOUNDARY
                else self.sigma_threshold)

    def confirm_hits_for(self, landmark_type: int) -> int:
        """Updates before a track of ``landmark_type`` is confirmed."""
        return self.boundary_confirm_hits if landmark_type == LandmarkType.VEHICLE_BOUNDARY else self.confirm_hits

    def publish_coast_frames_for(self, landmark_type: int) -> int:
        """Frames a confirmed track of ``landmark_type`` is published without an accepted update."""
        return (self.boundary_publish_coast_frames if landmark_type == LandmarkType.VEHICLE_BOUNDARY
                else self.publish_coast_frames)

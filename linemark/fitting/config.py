"""Typed configuration of the line-fitting stage (paper §3.2.3), with documented defaults.

All lengths in BEV pixels are at the :class:`~linemark.geometry.bev.BevSpec` the masks come in;
lengths in metres are converted with ``BevSpec.m_per_px`` so the defaults hold at any resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from linemark.errors import ConfigError
from linemark.geometry.rig import CAMERA_ORDER
from linemark.landmarks import BOUNDARY_MAX_LATERAL_M, BOUNDARY_PAD_M, BOUNDARY_ROW_TOL_M

FIT_METHODS = ("oriented", "paper")


@dataclass(frozen=True)
class FittingConfig:
    """Parameters of :func:`linemark.fitting.fit_frame`.

    ``method``: ``"paper"`` = Algorithm 1 exactly (horizontal scan lines over the whole class mask,
    one pass); ``"oriented"`` = Algorithm 1 run per orientation group of connected components, on the
    mask rotated so that the group runs vertically, repeated on the pixels no fitted line explains
    (so lines perpendicular to the heading, paper Fig. 12a, and lines of different scan-line counts work).
    """

    method: str = "oriented"
    scan_interval_px: int = 4          # rows between two scan lines (Algorithm 1 step 1)
    min_scan_rows: int = 3             # fewer kept scan lines than this -> no line (step 3)
    min_run_px: int = 1                # runs shorter than this are not intersections (1 = the paper)
    min_line_length_m: float = 1.0     # fitted lines with a shorter visible extent are dropped
    min_solid_length_m: float = 2.0    # ... and solid ones (parking, median) shorter than this (see gaps.py)
    split_gap_m: float = 3.0           # solid lines (parking, median) are cut where their paint stops this long (0: never)
    extent_tolerance_px: float = 4.0   # mask runs this close to a fitted line give its visible extent
    max_passes: int = 3                # "oriented": Algorithm 1 repeats on unexplained pixels
    min_component_px: int = 25         # "oriented": smaller connected components are ignored
    orientation_cluster_deg: float = 20.0  # "oriented": components this close in angle scan together
    collinear_gap_px: float = 10.0      # pieces of one group whose centre offsets across it differ more are separate lines
    rotate_above_deg: float = 20.0     # "oriented": groups closer than this to vertical are not rotated
    steep_run_px: int = 16             # "oriented": no run longer than this -> all lines steep, no rotation
    parking_min_run_m: float = 1.2     # longitudinal traversal: runs shorter than this (dividers) go
    parking_group_gap_px: int = 3      # columns of kept runs closer than this belong to one line
    # "oriented": a parking line too short to keep has its extent grown over its class's pixels within
    # extent_tolerance_px of it, up to this far beyond either end, across gaps of at most parking_extend_gap_m
    # (gaps.extend_to_paint: a ragged line's traversal keeps runs over only part of it); 0: never
    parking_extend_m: float = 2.0
    parking_extend_gap_m: float = 0.3
    # one painted stroke carries one class: where a parking line and a lane / median line run along each other
    # (fit.one_class_per_stroke: within this many px across, over half the shorter one), the shorter is dropped
    # (a network paints a slot's entrance line partly as median); 0: both are kept
    stroke_tolerance_px: float = 4.0
    # the aisle angle the parking lines are traversed along (and the rows' lean is read against): lane / median lines
    # more than this apart in angle form separate clusters, and with several the one nearest the prior (the last
    # frames' aisle angle carried by odometry) gives it, else the heaviest (fit.aisle_angle); 0: the mean of all
    aisle_cluster_deg: float = 20.0
    # the pipeline's aisle prior is a running mean of the frames' aisle angles in the world frame (carried into each
    # ego frame by odometry); each frame moves it by the share 1 - this (0: the last frame's angle alone)
    aisle_prior_memory: float = 0.8
    # with an aisle prior, lane / median lines more than this off both the prior and the angle across it are
    # dropped (fit.on_grid: a garage's aisles are a grid; an angled row's slot divider painted as a median is
    # neither, docs/fitting.md); 0: never
    grid_tolerance_deg: float = 15.0
    boundary_assoc_m: float = 0.25     # multi-view association of vehicle key points (paper §3.3.1)
    # beyond the paper: two key points of different cameras are one car also when they are within
    # boundary_assoc_along_m along the ego heading and boundary_assoc_across_m across it (one car's two views disagree
    # mostly across: the front camera's view of a car 4-6 m ahead is 0.3-0.8 m off, where cars in a row stand
    # 2.5 m or more apart along it; docs/fitting.md, session 38); 0: the radius alone
    boundary_assoc_along_m: float = 1.0
    boundary_assoc_across_m: float = 1.2
    # the merged car's position (with a key-point noise model): "mean", the inverse-variance weighted mean of its
    # views; "best", the view with the smallest variance (the mean of a right view and a grossly wrong one is wrong)
    boundary_merge: str = "mean"
    boundary_lateral_tol_m: float = BOUNDARY_ROW_TOL_M    # cars this much farther out than the nearest still count
    boundary_max_lateral_m: float = BOUNDARY_MAX_LATERAL_M   # key points farther out to the side (or outside the BEV) are ignored
    boundary_extent_pad_m: float = BOUNDARY_PAD_M     # the line extends this far beyond the first and last key point
    # with a key-point noise model (the network's), boundary lines with a shorter extent in the BEV are dropped: 2.0
    # is the evaluation's shortest landmark (docs/metrics.md), so a row of one car (2 pads = 1.8 m) goes, which is
    # where most false boundary lines came from (a false parked car, or a car across the ego's path;
    # docs/evaluation.md, session 22); exact key points (ground truth) keep min_line_length_m, as the shared rule
    boundary_min_length_m: float = 2.0
    # with a key-point noise model (``keypoint_std_m``), each side's row is re-selected as the cars within this
    # lateral distance of its median offset (twice: the window centred on the row, not anchored at its nearest
    # car, which under key-point noise is the most inward error); 0, or exact key points (no noise model: ground
    # truth): the anchored row of the shared definition (landmarks.BOUNDARY_ROW_TOL_M), as ground truth draws it
    boundary_recentre_m: float = 0.8
    # ... but only a row whose anchor is noisy: its nearest car's key-point std above this, m; a row anchored at a
    # precise car keeps the anchored row of the shared definition (the anchor is then not an inward error).
    # None (shipped): every row is re-centred
    boundary_recentre_min_std_m: float | None = None
    boundary_min_score: float = 0.5    # vehicle boxes below this score are not key points
    boundary_parked_only: bool = True  # only boxes flagged parked (stationary) give key points
    # key-point noise (std, m) of one box's ground key point per camera (CAMERA_ORDER: front, rear, left, right) at up
    # to ``keypoint_noise_ref_m`` from the ego centre, growing linearly beyond: given, it weights the views of a car in
    # the multi-view association, the cars of a row in the raw boundary line and each car's measurement in the
    # backend's car filter (``parked_cars``), and it switches on the re-centred row (``boundary_recentre_m``);
    # None (the default): the perception's own (``Perception.keypoint_std_m``: the network's from its sidecar,
    # ``python -m linemark.eval.keypoints --write-sidecar``; the shipped one's 0.56 / 0.56 / 0.30 / 0.30), else
    # none: plain means, the anchored row and the filter's own ``car_meas_std_m`` (ground truth's key points are exact)
    keypoint_std_m: tuple[float, float, float, float] | None = None
    keypoint_noise_ref_m: float = 4.0
    # with a key-point noise model, the noise of a key point that carries a refiner's spread
    # (``VehicleBoxes.contact_spread_px``) is read from this table instead of its camera's: ((x_m ...), (std_m ...)),
    # std (m) against the spread times the ground's lateral metres per camera pixel at the key point (x, m;
    # ``linemark.fitting.boundary.spread_std_m``: linear between the points, held beyond the ends). None (the
    # default): the perception's (the refiner's sidecar, ``python -m linemark.eval.keypoints --write-sidecar``),
    # else none; ``keypoint_spread`` False: never (every key point its camera's noise)
    keypoint_spread_std: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    keypoint_spread: bool = True
    # the cameras whose boxes give key points at all; None: every camera (the side cameras alone: see session 19)
    keypoint_cameras: tuple[str, ...] | None = None
    # the boundary line is placed this far farther from the ego than its cars' (weighted) mean, m: a knob for
    # calibrating a perception's offset; 0, because the shipped network's changes sign between sequences (docs/evaluation.md)
    boundary_outward_m: float = 0.0
    # the cars' key points refined laterally by their contact shadow in the stitched BEV (linemark.fitting.contact),
    # with a key-point noise model only: a car's footprint edge is where the floor's luminance falls below this
    # ratio of its own (0: off); searched this far either side of the key point, on the BEV rows this far
    # along x either side of it, with the floor's luminance from the innermost ``contact_ground_m``; a car needs
    # an edge on this share of its rows; a refined car's variance is at most ``contact_std_m`` ** 2. 0.82: measured on
    # the tuning layouts' true key points (docs/fitting.md); ground truth's exact key points are never refined
    contact_ratio: float = 0.82
    contact_search_m: float = 0.6
    contact_rows_m: float = 0.4
    contact_ground_m: float = 0.25
    contact_min_rows: float = 0.5
    contact_std_m: float = 0.12
    # a car whose shadow edge (after the angled-row shift) lies more than this far from its key point, m, is not
    # moved: the edge disagrees with the key point by more than the key points' own error. None: no limit (shipped)
    contact_max_shift_m: float | None = None
    # whether the contact step also moves the cars the key-point refiner placed (a finite refiner spread on one of
    # their key points). False (shipped, session 36): the refined key points (median lateral error 0.04 m) are
    # better than the shadow edge read from them; the step moves only the network's own key points
    contact_refined: bool = False
    # those refined cars, in an angled row (as step 5), are put this far further out, m: the refiner's own inward bias
    # on slanted edges. None takes the perception's calibration (the refiner's sidecar, ``contact.refined_outward_m``),
    # 0 without one; 0: no correction. Only with ``contact_refined`` False
    contact_refined_outward_m: float | None = None
    # angled rows: on a side whose slot dividers lean more than ``contact_angled_lean_deg`` from the aisle's normal
    # (linemark.fitting.contact.row_lean_deg) a refined car is put ``contact_angled_outward_m`` further out (its
    # facing edge is slanted, and the shadow edge at the key point's x lies inward of the edge's middle). A
    # calibration of the perception's key points: None takes the perception's (the model's sidecar, measured by
    # python -m linemark.eval.contact --write-sidecar; docs/fitting.md), 0 without one; 0: no correction
    contact_angled_lean_deg: float = 10.0
    contact_angled_outward_m: float | None = None

    @property
    def aisle_clusters_deg(self) -> float:
        """The ``aisle_cluster_deg`` the fit applies: 0 (the mean angle of all lines) for ``method`` 'paper'."""
        return 0.0 if self.method == "paper" else self.aisle_cluster_deg

    def __post_init__(self) -> None:
        if self.method not in FIT_METHODS:
            raise ConfigError(f"fitting config: field 'method' is {self.method!r}, expected one of {FIT_METHODS}")
        if self.scan_interval_px < 1:
            raise ConfigError(f"fitting config: field 'scan_interval_px' must be >= 1, got {self.scan_interval_px}")
        if self.min_scan_rows < 2:
            raise ConfigError(f"fitting config: field 'min_scan_rows' must be >= 2, got {self.min_scan_rows}")
        if self.split_gap_m < 0:
            raise ConfigError(f"fitting config: field 'split_gap_m' must be >= 0, got {self.split_gap_m}")
        if self.max_passes < 1:
            raise ConfigError(f"fitting config: field 'max_passes' must be >= 1, got {self.max_passes}")
        if self.boundary_recentre_min_std_m is not None and not self.boundary_recentre_min_std_m >= 0.0:
            raise ConfigError("fitting config: field 'boundary_recentre_min_std_m' must be >= 0 m or None, got "
                              f"{self.boundary_recentre_min_std_m}")
        if not 0.0 <= self.boundary_recentre_m < 5.0:
            raise ConfigError(f"fitting config: field 'boundary_recentre_m' must lie in [0, 5) m, got {self.boundary_recentre_m}")
        if not abs(self.boundary_outward_m) < 2.0:      # also NaN: a calibration, not another row of cars
            raise ConfigError(f"fitting config: field 'boundary_outward_m' must lie in (-2, 2) m, got {self.boundary_outward_m}")
        if self.keypoint_spread_std is not None:
            xs, sd = (tuple(float(v) for v in t) for t in self.keypoint_spread_std)
            if len(xs) < 2 or len(xs) != len(sd) or any(b <= a for a, b in zip(xs, xs[1:], strict=False)) \
                    or xs[0] < 0 or min(sd) <= 0:
                raise ConfigError("fitting config: field 'keypoint_spread_std' must be ((x_m ...), (std_m ...)): >= 2 "
                                  f"strictly increasing x >= 0 and as many stds > 0, got {self.keypoint_spread_std}")
        if self.keypoint_std_m is not None and (len(self.keypoint_std_m) != 4 or not all(float(v) > 0 for v in self.keypoint_std_m)):
            raise ConfigError(f"fitting config: field 'keypoint_std_m' must be 4 stds > 0 (front, rear, left, right), "
                              f"got {self.keypoint_std_m}")
        if self.keypoint_cameras is not None and (not self.keypoint_cameras or not set(self.keypoint_cameras) <= set(CAMERA_ORDER)):
            raise ConfigError(f"fitting config: field 'keypoint_cameras' must name some of {CAMERA_ORDER}, "
                              f"got {self.keypoint_cameras}")
        if not 0.0 <= self.aisle_cluster_deg < 90.0:
            raise ConfigError(f"fitting config: field 'aisle_cluster_deg' must lie in [0, 90), got {self.aisle_cluster_deg}")
        if not self.stroke_tolerance_px >= 0:
            raise ConfigError(f"fitting config: field 'stroke_tolerance_px' must be >= 0, got {self.stroke_tolerance_px}")
        if self.parking_extend_m < 0 or not self.parking_extend_gap_m > 0:
            raise ConfigError(f"fitting config: fields 'parking_extend_m' ({self.parking_extend_m}) must be >= 0 and "
                              f"'parking_extend_gap_m' ({self.parking_extend_gap_m}) > 0")
        if not 0.0 <= self.grid_tolerance_deg <= 45.0:
            raise ConfigError(f"fitting config: field 'grid_tolerance_deg' must lie in [0, 45], got {self.grid_tolerance_deg}")
        if not 0.0 <= self.aisle_prior_memory < 1.0:
            raise ConfigError(f"fitting config: field 'aisle_prior_memory' must lie in [0, 1), got {self.aisle_prior_memory}")
        if not 0.0 <= self.contact_ratio < 1.0:
            raise ConfigError(f"fitting config: field 'contact_ratio' must lie in [0, 1), got {self.contact_ratio}")
        if not 0.0 < self.contact_angled_lean_deg < 90.0:
            raise ConfigError(f"fitting config: field 'contact_angled_lean_deg' must lie in (0, 90), got {self.contact_angled_lean_deg}")
        if self.contact_angled_outward_m is not None and not 0.0 <= self.contact_angled_outward_m <= self.contact_search_m:
            raise ConfigError(f"fitting config: field 'contact_angled_outward_m' must lie in [0, contact_search_m "
                              f"({self.contact_search_m})], got {self.contact_angled_outward_m}")
        if self.contact_refined_outward_m is not None and not 0.0 <= self.contact_refined_outward_m <= self.contact_search_m:
            raise ConfigError(f"fitting config: field 'contact_refined_outward_m' must lie in [0, contact_search_m "
                              f"({self.contact_search_m})], got {self.contact_refined_outward_m}")
        if self.contact_max_shift_m is not None and not self.contact_max_shift_m > 0:
            raise ConfigError(f"fitting config: field 'contact_max_shift_m' must be > 0 or None, got {self.contact_max_shift_m}")
        if not 0.0 < self.contact_min_rows <= 1.0:
            raise ConfigError(f"fitting config: field 'contact_min_rows' must lie in (0, 1], got {self.contact_min_rows}")
        if not self.contact_ground_m < self.contact_search_m:
            raise ConfigError(f"fitting config: field 'contact_ground_m' must be < contact_search_m "
                              f"({self.contact_search_m}), got {self.contact_ground_m}")
        if self.boundary_merge not in ("mean", "best"):
            raise ConfigError(f"fitting config: field 'boundary_merge' must be 'mean' or 'best', got {self.boundary_merge!r}")
        for name in ("boundary_assoc_along_m", "boundary_assoc_across_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(f"fitting config: field '{name}' must be a finite number >= 0, got {getattr(self, name)}")
        for name in ("min_line_length_m", "boundary_min_length_m", "min_solid_length_m", "extent_tolerance_px", "parking_min_run_m", "boundary_assoc_m",
                     "keypoint_noise_ref_m", "contact_search_m", "contact_rows_m", "contact_ground_m", "contact_std_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"fitting config: field '{name}' must be > 0, got {getattr(self, name)}")

"""The stationary-vehicle boundary line (paper §3.2.3 and §3.3.1 multi-view consistency).

1. key point of every (parked, confident) vehicle box: its ground-contact key point ``contact_uv``
   (the middle of the footprint edge facing the ego; ground truth carries it, LineMarkNet regresses it
   from the box centre), placed on the ground with the fisheye IPM
   (:func:`linemark.geometry.ipm.pixel_to_ground`, tabulated: :class:`GroundLut`). When the source gives
   no contact points at all (an older sequence or model), the paper's key point is used instead: the
   mid-point of the bottom edge of every box not cut by the image border. Under fisheye distortion that point is not on the car's contact line (the box's mid
   column is not where the facing edge touches the bottom row): 0.4-1.5 m towards the ego for side
   cameras on the synthetic garage, which is why the contact key point exists (``docs/fitting.md``);
2. multi-view association: two key points from *different* cameras are the same car when they are
   within ``boundary_assoc_m`` (25 cm, paper §3.3.1); associated points are averaged (with a key-point noise
   model, ``keypoint_std_m`` per camera: by inverse variance, :func:`parked_cars`);
3. per side (left y > 0, right y < 0), among the cars outside the ego's width and inside the BEV: the
   cars closest to the ego laterally (within ``boundary_lateral_tol_m`` of the nearest one);
4. the boundary is the line through them parallel to the ego heading (heading 0, lateral = the mean
   y of those cars; with a noise model the row is first re-centred on its median, ``boundary_recentre_m``,
   and the mean is weighted), from the first to the last of them, padded by ``boundary_extent_pad_m`` (half a
   car's facing edge: the key point is the edge's middle) and clipped to the BEV.
"""

from __future__ import annotations

import statistics

import numpy as np

from linemark.fitting.config import FittingConfig
from linemark.fitting.lines import FittedLine, detections_from_lines
from linemark.geometry.bev import BevSpec
from linemark.geometry.ipm import pixel_to_ground
from linemark.geometry.rig import CAMERA_ORDER, Rig
from linemark.landmarks import LandmarkType
from linemark.structures import LineDetections, VehicleBoxes

BOUNDARY_DIRECTION_PX = (0.0, -1.0)    # the BEV direction (du, dv) of every boundary line: the ego heading


class GroundLut:
    """The fisheye IPM (:func:`pixel_to_ground`) of one camera tabulated every ``step_px`` pixels
    (default: width / 320) and
    interpolated bilinearly: the exact IPM inverts the lens model iteratively (milliseconds per call), the
    table makes key points cost microseconds. Points outside the image, or next to a cell without ground
    (at the horizon, tens of metres away), are NaN."""

    def __init__(self, rig_camera, step_px: int | None = None) -> None:
        w, h = rig_camera.image_size
        step_px = step_px or max(1, int(round(w / 320)))   # same angular density at any image size
        self.cam, self.step = rig_camera, step_px
        us = np.arange(0, w + step_px, step_px, dtype=np.float64)
        vs = np.arange(0, h + step_px, step_px, dtype=np.float64)
        gu, gv = np.meshgrid(us, vs)
        self.table = pixel_to_ground(rig_camera, np.stack([gu.ravel(), gv.ravel()], 1))[:, :2].reshape(len(vs), len(us), 2)

    def __call__(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 2) ground (x, y) ego metres (NaN where the ray misses the ground)."""
        px = np.asarray(pixels, np.float64).reshape(-1, 2)
        ny, nx = self.table.shape[:2]
        f = px / self.step
        i0 = np.clip(np.floor(f).astype(int), 0, [nx - 2, ny - 2])
        a = np.clip(f - i0, 0, 1)
        t = self.table
        c00, c10 = t[i0[:, 1], i0[:, 0]], t[i0[:, 1], i0[:, 0] + 1]
        c01, c11 = t[i0[:, 1] + 1, i0[:, 0]], t[i0[:, 1] + 1, i0[:, 0] + 1]
        out = ((1 - a[:, :1]) * (1 - a[:, 1:]) * c00 + a[:, :1] * (1 - a[:, 1:]) * c10
               + (1 - a[:, :1]) * a[:, 1:] * c01 + a[:, :1] * a[:, 1:] * c11)
        outside = ~np.all((f >= 0) & (f <= [nx - 1, ny - 1]), axis=1)
        out[outside] = np.nan
        return out


_LUTS: dict[tuple[int, str], GroundLut] = {}


def _lut(rig: Rig, cam) -> GroundLut:
    key = (id(rig.cameras[cam]), str(cam))
    if key not in _LUTS or _LUTS[key].cam is not rig.cameras[cam]:
        _LUTS[key] = GroundLut(rig.cameras[cam])
    return _LUTS[key]


class _RigLut:
    """The :class:`GroundLut` of every camera of a rig in one flat table, so that the key points of all
    cameras are looked up in one vectorised call (the same bilinear interpolation, value for value)."""

    def __init__(self, rig: Rig) -> None:
        self.luts = [_lut(rig, cam) for cam in CAMERA_ORDER]
        # (2, S): the x and the y of every cell of every table, as rows (numpy is slow on (S, 2) columns)
        self.flat = np.concatenate([lt.table.reshape(-1, 2) for lt in self.luts]).T.copy()
        sizes = [lt.table.shape[0] * lt.table.shape[1] for lt in self.luts]
        self.offset = np.concatenate(([0], np.cumsum(sizes)[:-1])).astype(np.int64)
        self.nxy = np.array([(lt.table.shape[1], lt.table.shape[0]) for lt in self.luts], np.int64)
        self.corner = np.array([[0], [0], [1], [1]])          # the 4 cells c00, c10, c01, c11: row offset
        self.corner_u = np.array([[0], [1], [0], [1]])        # and column offset
        self.step = np.array([lt.step for lt in self.luts], np.float64)
        self.same_tables = bool(np.all(self.nxy == self.nxy[0]) and np.all(self.step == self.step[0]))
        # the usual case's constants: the row length, (2, 1) the last cell's and the last corner's index (u, v),
        # (4, 1) the offsets of a cell's 4 corners in the flat table
        nxy = self.nxy[0][:, None]
        self.nx, self.last_cell, self.last_corner = nxy[0], nxy - 2, nxy - 1
        self.corner_cells = self.corner * self.nx + self.corner_u
        self.image_wh = np.array([rig[cam].image_size for cam in CAMERA_ORDER], np.float64)

    def valid_for(self, rig: Rig) -> bool:
        return all(lt.cam is rig.cameras[cam] for lt, cam in zip(self.luts, CAMERA_ORDER, strict=True))

    def __call__(self, pixels: np.ndarray, camera: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of cameras ``camera`` (N,) (indices into CAMERA_ORDER) -> (N, 2) ground (x, y), as
        ``GroundLut.__call__`` per camera (the same operations on each value). Worked on (2, N) rows, u and v
        (x and y) apart: the result is the transpose of a (2, N) array."""
        if self.same_tables:                                    # the usual case: one table size and step
            step, nx, last_cell, last_corner = self.step[0], self.nx, self.last_cell, self.last_corner
            corners = self.corner_cells
        else:
            nxy, step = self.nxy[camera].T, self.step[camera]   # (2, N), (N,)
            nx, last_cell, last_corner = nxy[0], nxy - 2, nxy - 1
            corners = self.corner * nx + self.corner_u
        f = pixels.T / step                                     # (2, N) u, v in table cells
        # = np.clip(np.floor(f).astype(int), 0, last_cell): truncating is flooring once clipped at 0
        i0 = np.minimum(np.maximum(f.astype(np.int64), 0), last_cell)
        a = np.minimum(np.maximum(f - i0, 0.0), 1.0)
        cells = (self.offset[camera] + i0[1] * nx + i0[0]) + corners     # (4, N)
        c = self.flat[:, cells]                                 # (2, 4, N): x, y of c00, c10, c01, c11
        au, av = a
        bu, bv = 1 - au, 1 - av
        out = bu * bv * c[:, 0] + au * bv * c[:, 1] + bu * av * c[:, 2] + au * av * c[:, 3]
        inside = (f >= 0) & (f <= last_corner)
        out[:, ~(inside[0] & inside[1])] = np.nan
        return out.T


_RIG_LUTS: dict[int, _RigLut] = {}


def _rig_lut(rig: Rig) -> _RigLut:
    lut = _RIG_LUTS.get(id(rig))
    if lut is None or not lut.valid_for(rig):
        lut = _RIG_LUTS[id(rig)] = _RigLut(rig)
    return lut


def keypoints_to_ground(rig: Rig, pixels: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """(N, 2) fisheye pixels of cameras ``camera`` (N,) (indices into CAMERA_ORDER) -> (N, 2) ground (x, y) ego
    metres by the rig's tabulated IPM (NaN where the ray misses the ground or the pixel is outside the image)."""
    return _rig_lut(rig)(np.asarray(pixels, np.float64).reshape(-1, 2), np.asarray(camera, np.int64).reshape(-1))


def vehicle_keypoints(vehicles: VehicleBoxes, rig: Rig, cfg: FittingConfig, with_index: bool = False):
    """Ground key points of the usable boxes -> ((M, 2) ego x, y metres, (M,) camera index), camera by
    camera in ``CAMERA_ORDER``, boxes in their order within a camera (all cameras in one vectorised pass);
    ``with_index``: and (M,) each key point's box (its index in ``vehicles``) third."""
    # a source that gives contact points at all (ground truth v2, LineMarkNet) is trusted alone: its boxes
    # without one (the contact outside the view) are skipped, not replaced by the biased bottom mid-point
    finite = np.isfinite(vehicles.contact_uv)
    legacy = not finite.any()
    # (the int8 camera index as uint8: a negative one is >= 128, out of range as well)
    ok = (vehicles.scores >= cfg.boundary_min_score) & (vehicles.camera.view(np.uint8) < len(CAMERA_ORDER))
    if not legacy:
        ok &= finite[:, 0] & finite[:, 1]
    if cfg.boundary_parked_only:
        ok &= vehicles.parked
    if cfg.keypoint_cameras is not None and len(set(cfg.keypoint_cameras)) < len(CAMERA_ORDER):
        ok &= np.isin(vehicles.camera, [CAMERA_ORDER.index(c) for c in cfg.keypoint_cameras])
    idx = ok.nonzero()[0]
    if len(idx) == 0:
        return (np.zeros((0, 2)), np.zeros(0, np.int8)) + ((np.zeros(0, np.intp),) if with_index else ())
    idx = idx[vehicles.camera[idx].argsort(kind="stable")]      # camera by camera, box order within a camera
    cam = vehicles.camera[idx].astype(np.int64)
    lut = _rig_lut(rig)
    if not legacy:
        px = vehicles.contact_uv[idx].astype(np.float64)
    else:                                   # no contact points at all: the paper's key point
        b = vehicles.boxes_xyxy[idx].astype(np.float64)
        w, h = lut.image_wh[cam, 0], lut.image_wh[cam, 1]
        # a box cut by the image border has no true bottom mid-point (the car continues outside)
        uncut = (b[:, 3] < h - 1.5) & (b[:, 0] > 0.5) & (b[:, 2] < w - 1.5)
        px, cam, idx = np.stack([(b[:, 0] + b[:, 2]) / 2.0, b[:, 3]], axis=1)[uncut], cam[uncut], idx[uncut]
    g = lut(px, cam)
    good = np.isfinite(g[:, 0] + g[:, 1])               # = np.all(np.isfinite(g), axis=1) (metres, or NaN)
    if with_index:
        return g[good], cam[good].astype(np.int8), idx[good]
    return g[good], cam[good].astype(np.int8)


# +u, -u, +v, -v: one camera pixel each way (lateral_m_per_px's central differences)
_LATERAL_OFFSETS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def lateral_m_per_px(rig: Rig, pixels: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """(N,) metres across the ego heading (ego y) that one camera pixel of error moves a ground key point at
    ``pixels`` (N, 2) of cameras ``camera`` (N,), for an error in a random direction: the root mean square of
    the y-derivatives along u and v of the tabulated IPM (central differences over +-1 px). NaN where the IPM
    misses the ground."""
    px = np.asarray(pixels, np.float64).reshape(-1, 2)
    cam = np.asarray(camera, np.int64).reshape(-1)
    n = len(px)
    # the four offset pixels of every key point in one look-up (elementwise: the values of four calls)
    y = _rig_lut(rig)(np.concatenate([px + _LATERAL_OFFSETS[k] for k in range(4)]), np.tile(cam, 4))[:, 1]
    du, dv = (y[:n] - y[n:2 * n]) / 2.0, (y[2 * n:3 * n] - y[3 * n:]) / 2.0
    return np.sqrt((du ** 2 + dv ** 2) / 2.0)


def spread_std_m(rig: Rig, pixels: np.ndarray, camera: np.ndarray, spread_px: np.ndarray,
                 table: tuple[tuple[float, ...], tuple[float, ...]]) -> np.ndarray:
    """(N,) ground noise (std, m) of key points at ``pixels`` (N, 2) of cameras ``camera`` (N,) whose refiner
    spread is ``spread_px`` (N,) camera pixels: ``table`` ((x_m ...), (std_m ...)) read at the spread times the
    ground's lateral metres per pixel there (:func:`lateral_m_per_px`), linearly between its points and held
    beyond its ends (``FittingConfig.keypoint_spread_std``). NaN where the spread or the IPM is."""
    x = np.asarray(spread_px, np.float64).reshape(-1) * lateral_m_per_px(rig, pixels, camera)
    out = np.interp(np.nan_to_num(x), np.asarray(table[0], np.float64), np.asarray(table[1], np.float64))
    return np.where(np.isfinite(x), out, np.nan)


def associate_views(points_m: np.ndarray, camera: np.ndarray, radius_m: float,
                    var_m2: np.ndarray | None = None) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Merge key points of different cameras closer than ``radius_m`` (union-find) -> (K, 2) cars, in the
    order of their union-find roots: the mean of their key points. With ``var_m2`` (M,) the key points'
    variances m^2: the inverse-variance weighted mean, and ((K, 2) cars, (K,) their variances) is returned."""
    return _merge_views(points_m, view_groups(points_m, camera, radius_m), var_m2)


def view_groups(points_m: np.ndarray, camera: np.ndarray, radius_m: float, along_m: float = 0.0,
                across_m: float = 0.0) -> np.ndarray | None:
    """The car of each key point (M, 2) ego m of cameras ``camera`` (M,) as :func:`associate_views` merges them:
    (M,) int64 car indices, in the order of their union-find roots; None when no two key points merge (every key
    point is a car, in its order). Two key points of different cameras merge when they are closer than
    ``radius_m``, or (``along_m`` and ``across_m`` both > 0) within ``along_m`` in x and ``across_m`` in y."""
    n = len(points_m)
    if n < 2:
        return None
    x, y = points_m[:, 0], points_m[:, 1]
    dx, dy = x[:, None] - x[None], y[:, None] - y[None]
    close = np.sqrt(dx * dx + dy * dy) < radius_m                                            # = np.linalg.norm
    if along_m > 0 and across_m > 0:
        close |= (np.abs(dx) <= along_m) & (np.abs(dy) <= across_m)
    close &= camera[:, None] != camera[None]
    ii, jj = np.divmod(close.ravel().nonzero()[0], n)   # row-major (flat: numpy's 2-D nonzero is slow)
    upper = ii < jj                                     # each pair once, i < j
    if not upper.any():                    # nothing to merge: every key point is a car
        return None
    ii, jj = ii[upper], jj[upper]
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
        parent[find(i)] = find(j)
    roots = [find(i) for i in range(n)]
    index = {r: k for k, r in enumerate(sorted(set(roots)))}
    return np.array([index[r] for r in roots], np.int64)


def _merge_views(points_m: np.ndarray, lab: np.ndarray | None, var_m2: np.ndarray | None = None,
                 best: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The cars of :func:`associate_views` from the key points' groups ``lab`` (:func:`view_groups`); ``best``
    (with ``var_m2``): each car is its view with the smallest variance (the first of equal ones), with that
    variance, instead of their inverse-variance weighted mean."""
    if lab is None:
        xy = np.asarray(points_m, np.float64).reshape(-1, 2).copy()
        return xy if var_m2 is None else (xy, np.asarray(var_m2, np.float64).reshape(-1).copy())
    if var_m2 is not None and best:
        v = np.asarray(var_m2, np.float64).reshape(-1)
        order = np.lexsort((np.arange(len(v)), v, lab))             # by car, then variance, then index
        first = order[np.r_[True, lab[order][1:] != lab[order][:-1]]]   # (K,) each car's best view, car order
        return np.asarray(points_m, np.float64)[first].copy(), v[first].copy()
    if var_m2 is not None:
        w = 1.0 / np.asarray(var_m2, np.float64).reshape(-1)
        sw = np.bincount(lab, w)
        xy = np.stack([np.bincount(lab, w * points_m[:, 0]) / sw, np.bincount(lab, w * points_m[:, 1]) / sw], axis=1)
        return xy, 1.0 / sw
    cnt = np.bincount(lab).astype(np.float64)
    return np.stack([np.bincount(lab, points_m[:, 0]) / cnt, np.bincount(lab, points_m[:, 1]) / cnt], axis=1)


def keypoint_variance(points_m: np.ndarray, std_m: np.ndarray | float, ref_m: float) -> np.ndarray:
    """(M,) m^2: the variance of ground key points (M, 2) ego m whose noise is ``std_m`` (scalar or (M,)) at up
    to ``ref_m`` from the ego centre and grows linearly beyond (the fisheye IPM stretches a pixel with
    distance)."""
    p = np.asarray(points_m, np.float64).reshape(-1, 2)
    return (np.asarray(std_m, np.float64) * np.maximum(1.0, np.hypot(p[:, 0], p[:, 1]) / ref_m)) ** 2


def _finite_boxes(vehicles: VehicleBoxes) -> VehicleBoxes:
    """The boxes whose coordinates are all finite (``vehicles`` itself when every one is: the usual case)."""
    if np.isfinite(vehicles.boxes_xyxy).all():          # no per-box test
        return vehicles
    return vehicles[np.all(np.isfinite(vehicles.boxes_xyxy), axis=1)]


def vehicle_cars(vehicles: VehicleBoxes, rig: Rig, cfg: FittingConfig) -> np.ndarray:
    """Steps 1-2: the parked cars of a frame as (K, 2) ego x, y metres (key points, views associated);
    boxes with a non-finite coordinate are ignored."""
    pts, cams = vehicle_keypoints(_finite_boxes(vehicles), rig, cfg)
    if len(pts) == 0:
        return np.zeros((0, 2))
    return associate_views(pts, cams, cfg.boundary_assoc_m)


def parked_cars(vehicles: VehicleBoxes, rig: Rig, cfg: FittingConfig, with_refined: bool = False):
    """Steps 1-2 with each key point weighted by its camera's noise (``cfg.keypoint_std_m``, growing beyond
    ``cfg.keypoint_noise_ref_m``: :func:`keypoint_variance`): ((K, 2) ego x, y metres of the parked cars, (K,)
    the variance m^2 of each, after the inverse-variance merge of its views). The pipeline's cars: the raw
    boundary line weights its row by them, and the backend's car filter takes them as measurement noise.
    Without ``keypoint_std_m`` (None, the default): :func:`vehicle_cars` and None.

    ``with_refined``: and third (K,) bool, the cars with at least one key point the refiner placed (a finite
    ``VehicleBoxes.contact_spread_px``; all False without a noise model)."""
    if cfg.keypoint_std_m is None:
        cars = vehicle_cars(vehicles, rig, cfg)
        return (cars, None, np.zeros(len(cars), bool)) if with_refined else (cars, None)
    vehicles = _finite_boxes(vehicles)
    pts, cams, idx = vehicle_keypoints(vehicles, rig, cfg, with_index=True)
    if len(pts) == 0:
        return (np.zeros((0, 2)), np.zeros(0)) + ((np.zeros(0, bool),) if with_refined else ())
    var = keypoint_variance(pts, np.asarray(cfg.keypoint_std_m, np.float64)[cams.astype(np.intp)], cfg.keypoint_noise_ref_m)
    spread = vehicles.contact_spread_px[idx]
    refined = np.isfinite(spread)
    if cfg.keypoint_spread and cfg.keypoint_spread_std is not None:
        # the refined key points: their own noise, from the refiner's spread (the others: their camera's)
        k = refined.nonzero()[0]
        if len(k):
            sd = spread_std_m(rig, vehicles.contact_uv[idx[k]], cams[k], spread[k], cfg.keypoint_spread_std)
            ok = np.isfinite(sd)
            var[k[ok]] = sd[ok] ** 2
    lab = view_groups(pts, cams, cfg.boundary_assoc_m, cfg.boundary_assoc_along_m, cfg.boundary_assoc_across_m)
    cars, car_var = _merge_views(pts, lab, var, best=cfg.boundary_merge == "best")
    if not with_refined:
        return cars, car_var
    return cars, car_var, (refined if lab is None else np.bincount(lab, refined, minlength=len(cars)) > 0)


def boundary_from_cars(cars_m: np.ndarray, spec: BevSpec, half_width_m: float, cfg: FittingConfig,
                       var_m2: np.ndarray | None = None) -> list[FittedLine]:
    """Steps 3-4: left and right boundary lines (0, 1 or 2, left first) through cars (K, 2) ego metres,
    in BEV px at ``spec``; ``half_width_m``: half the ego's width (cars within it are not beside it).
    ``var_m2`` (K,) m^2, when given (the backend's filtered cars): the line's lateral offset is the
    inverse-variance weighted mean of the row's cars instead of their plain mean.
    Lines shorter than ``cfg.min_line_length_m`` inside the BEV are dropped, as every fitted line; with a key-point
    noise model (``keypoint_std_m``), those shorter than ``boundary_min_length_m`` too (a row of one car)."""
    return [FittedLine(LandmarkType.VEHICLE_BOUNDARY, np.array(p), np.array(BOUNDARY_DIRECTION_PX), -half, half, n)
            for p, half, n in boundary_segments(cars_m, spec, half_width_m, cfg, var_m2)]


def boundary_detections(cars_m: np.ndarray, spec: BevSpec, half_width_m: float, cfg: FittingConfig,
                        var_m2: np.ndarray | None = None) -> LineDetections:
    """``to_detections(boundary_from_cars(...), spec)`` (the same values), without the :class:`FittedLine`
    objects: the boundary rule the backend applies to its filtered cars every frame."""
    segs = boundary_segments(cars_m, spec, half_width_m, cfg, var_m2)
    if not segs:
        return LineDetections.empty()
    return detections_from_lines([int(LandmarkType.VEHICLE_BOUNDARY)] * len(segs), [p for p, _, _ in segs],
                                 [BOUNDARY_DIRECTION_PX] * len(segs), [(-half, half) for _, half, _ in segs], spec)


def boundary_segments(cars_m: np.ndarray, spec: BevSpec, half_width_m: float, cfg: FittingConfig,
                      var_m2: np.ndarray | None = None) -> list[tuple[tuple[float, float], float, int]]:
    """:func:`boundary_from_cars` in plain floats: per line (left first) its centre (u, v) BEV px, its half
    length px (the extent is [-half, half] along :data:`BOUNDARY_DIRECTION_PX` from the centre) and its number
    of cars."""
    x_min, x_max, y_min, y_max = spec.extent_m
    lat_max = min(cfg.boundary_max_lateral_m, max(-y_min, y_max))
    pad = cfg.boundary_extent_pad_m
    min_length = cfg.min_line_length_m if cfg.keypoint_std_m is None else max(cfg.min_line_length_m, cfg.boundary_min_length_m)
    pts = np.asarray(cars_m, np.float64).reshape(-1, 2).tolist()
    w = [1.0] * len(pts) if var_m2 is None else (1.0 / np.maximum(np.asarray(var_m2, np.float64).reshape(-1), 1e-6)).tolist()
    # per side (left: y > 0, first) the cars outside the ego's width and inside the BEV, as (x, |y|, weight)
    # (scalar math: a frame has a few dozen)
    rows: dict[float, list[tuple[float, float, float]]] = {1.0: [], -1.0: []}
    x_lo, x_hi = x_min - pad, x_max + pad
    for (x, y), wk in zip(pts, w, strict=True):
        ay = abs(y)
        if half_width_m < ay <= lat_max and x_lo <= x <= x_hi:
            rows[1.0 if y > 0 else -1.0].append((x, ay, wk))
    lines = []
    for side, c in rows.items():
        if not c:
            continue
        lat_lim = min(ay for _, ay, _ in c) + cfg.boundary_lateral_tol_m
        sel = [car for car in c if car[1] <= lat_lim]
        if cfg.boundary_recentre_m > 0 and cfg.keypoint_std_m is not None:     # noisy key points (see the config)
            lim = cfg.boundary_recentre_min_std_m
            # (the anchor: the row's nearest car; its weight is 1 / its variance)
            if lim is None or min(sel, key=lambda car: car[1])[2] * lim * lim < 1.0:
                sel = _recentred_row(c, sel, cfg.boundary_recentre_m)
        # their (weighted) mean offset (of |y|, signed after: the sums of -y are exactly the negated ones)
        y = side * (sum(wk * ay for _, ay, wk in sel) / sum(wk for _, _, wk in sel))
        y += side * cfg.boundary_outward_m                                     # away from the ego
        x0 = max(min(x for x, _, _ in sel) - pad, x_min)
        x1 = min(max(x for x, _, _ in sel) + pad, x_max)
        if x1 - x0 < min_length:
            continue
        p = (spec.ego_u - y / spec.m_per_px, spec.ego_v - (x0 + x1) / 2 / spec.m_per_px)   # ego_to_bev_px
        lines.append((p, (x1 - x0) / 2 / spec.m_per_px, len(sel)))
    return lines


def _recentred_row(cars: list[tuple[float, float, float]], row: list[tuple[float, float, float]], half_window_m: float,
                   rounds: int = 2) -> list[tuple[float, float, float]]:
    """The cars (x, |y|, weight) of one side within ``half_window_m`` laterally of the row's median offset,
    the median taken again on that set (``rounds`` times): a window centred on the row instead of anchored at
    its laterally nearest car. Under key-point noise the nearest car is the one that erred most towards the
    ego, so the anchored window takes in every inward error and cuts off the outward ones (the line lands
    inward); the centred one is symmetric. ``row`` (the anchored selection) when the window would be empty."""
    out = row
    for _ in range(rounds):
        mid = statistics.median([ay for _, ay, _ in out])     # (Python's: a handful of cars, no array)
        nxt = [car for car in cars if abs(car[1] - mid) <= half_window_m]
        if not nxt:
            break
        out = nxt
    return out


def fit_boundary(vehicles: VehicleBoxes, rig: Rig, spec: BevSpec, cfg: FittingConfig) -> list[FittedLine]:
    """Left and right stationary-vehicle boundary lines (0, 1 or 2 lines), in BEV px at ``spec``."""
    cars = vehicle_cars(vehicles, rig, cfg)
    if len(cars) == 0:
        return []
    return boundary_from_cars(cars, spec, rig.footprint.width_m / 2, cfg)

"""The thin pipeline: frame -> stitch -> perception -> line fitting -> filtering backend -> FrameResult.

    pipe = Pipeline(rig, bev_spec, config=PipelineConfig(), perception=GtPerception())
    res = pipe.process(frame)          # stateful over time (the Kalman backend); pipe.reset()

The perception stage is pluggable (:class:`Perception`): the ONNX network (:class:`NetPerception`),
an oracle returning the frame's ground-truth mask and boxes (:class:`GtPerception`), or that oracle
with documented, seeded noise (:class:`NoisyGtPerception`, for measuring what filtering does).
The pipeline never imports a UI or the Rerun SDK; sinks consume :class:`~linemark.results.FrameResult`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from linemark.backend import BackendConfig, LineTracker
from linemark.errors import ConfigError, SequenceError
from linemark.fitting import FittingConfig, fit_frame
from linemark.fitting.boundary import boundary_detections, parked_cars
from linemark.fitting.contact import moves_any, refine_by_contact
from linemark.fitting.fit import aisle_heading_of, fit_painted, painted_aisle_heading
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import Rig
from linemark.results import FrameResult
from linemark.structures import BevMasks, LineDetections, VehicleBoxes

__all__ = ["FitStage", "FrameResult", "GtPerception", "NetPerception", "NoisyGtPerception", "Perception", "Pipeline",
           "PipelineConfig", "make_perception", "run_sequence"]

PERCEPTIONS = ("net", "gt", "gt-noisy")


@dataclass(frozen=True)
class PipelineConfig:
    """One typed config for the whole pipeline. ``fitting`` holds the scan interval
    (``fitting.scan_interval_px``); ``backend`` the lambdas, sigma threshold, noise and gating;
    ``filtering`` False publishes the raw fits; ``score_threshold`` for the network's vehicle boxes;
    ``stitch`` False skips the BEV image when the perception does not need it (faster evaluation)."""

    fitting: FittingConfig = field(default_factory=FittingConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    filtering: bool = True
    score_threshold: float = 0.3
    stitch: bool = True

    @property
    def scan_interval_px(self) -> int:
        return self.fitting.scan_interval_px


class Perception(Protocol):
    """Frame (+ BEV image) -> (BevMasks at ``spec``, VehicleBoxes in fisheye pixels, timings_ms)."""

    name: str
    needs_images: bool
    # the ground noise (m) of its vehicle key points per camera (front, rear, left, right), None when they are
    # exact or unmeasured; the Pipeline takes it where ``FittingConfig.keypoint_std_m`` is None
    keypoint_std_m: tuple[float, float, float, float] | None
    # Optional attributes, read with getattr (absent = None): ``keypoint_bias_share`` the share of that noise that
    # is a bias of the car, and ``contact_angled_outward_m`` how far its cars in angled rows land inward after
    # the contact refinement (m); see :func:`resolve_config`

    def __call__(self, frame, bev: np.ndarray | None, spec: BevSpec) -> tuple[BevMasks, VehicleBoxes, dict[str, float]]: ...


def _gt_of(frame):
    if frame.gt is None:
        raise SequenceError(f"frame {frame.index}: no ground truth, perception 'gt' cannot run (use --perception net)")
    return frame.gt


class GtPerception:
    """Oracle: the frame's ground-truth BEV mask and vehicle boxes (a perfect network)."""

    name = "gt"
    needs_images = False
    keypoint_std_m = None          # exact key points

    def __call__(self, frame, bev, spec):
        gt = _gt_of(frame)
        if gt.bev_mask.shape != spec.shape:
            raise ConfigError(f"frame {frame.index}: ground-truth mask {gt.bev_mask.shape} differs from the BEV spec {spec.shape}")
        return BevMasks.from_labels(gt.bev_mask), gt.vehicles_2d, {}


@dataclass(frozen=True)
class NoiseModel:
    """Seeded perception noise on ground truth (see ``docs/backend.md``), per frame and independent:

    * the whole mask is shifted by N(0, ``shift_std_px``) px and rotated by N(0, ``rot_std_deg``) about the
      ego (vehicle pitch/roll and calibration error moving the BEV);
    * with probability ``outlier_p`` the shift is ``outlier_shift_px`` in a random direction (a bad frame);
    * with probability ``ghost_p`` a ghost stripe (a false painted line, 2-4 m) of a random class appears;
    * ``blobs`` false-positive blobs on average; each painted pixel row is thinned/thickened at random;
    * vehicle boxes: edges jitter by N(0, ``box_std_px``), each box is dropped with ``box_drop_p``.
    """

    shift_std_px: float = 1.5
    rot_std_deg: float = 0.4
    outlier_p: float = 0.04
    outlier_shift_px: float = 10.0
    ghost_p: float = 0.05
    blobs: float = 2.0
    box_std_px: float = 3.0
    box_drop_p: float = 0.05


class NoisyGtPerception:
    """Ground truth passed through :class:`NoiseModel`, seeded by (seed, frame index): reproducible."""

    name = "gt-noisy"
    needs_images = False
    keypoint_std_m = None

    def __init__(self, seed: int = 0, noise: NoiseModel = NoiseModel()) -> None:
        self.seed = int(seed)
        self.noise = noise

    def __call__(self, frame, bev, spec):
        gt = _gt_of(frame)
        rng = np.random.default_rng([self.seed, int(frame.index)])
        nz = self.noise
        lab = gt.bev_mask
        shift = rng.normal(0, nz.shift_std_px, 2)
        if rng.random() < nz.outlier_p:
            a = rng.uniform(0, 2 * np.pi)
            shift = nz.outlier_shift_px * np.array([np.cos(a), np.sin(a)])
        M = cv2.getRotationMatrix2D((float(spec.ego_u), float(spec.ego_v)), float(rng.normal(0, nz.rot_std_deg)), 1.0)
        M[:, 2] += shift
        lab = cv2.warpAffine(lab, M, spec.size_wh, flags=cv2.INTER_NEAREST, borderValue=0)
        k, kernel = rng.integers(-1, 2), np.ones((1, 2), np.uint8)
        if k > 0:      # thicker paint
            lab = cv2.dilate(lab, kernel)
        elif k < 0:    # thinner paint
            lab = np.where(cv2.erode((lab > 0).astype(np.uint8), kernel) > 0, lab, 0).astype(np.uint8)
        h, w = spec.shape
        for _ in range(rng.poisson(nz.blobs)):
            c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.ellipse(lab, c, (int(rng.integers(2, 7)), int(rng.integers(2, 7))), 0, 0, 360, int(rng.integers(1, 4)), -1)
        if rng.random() < nz.ghost_p:
            length = rng.uniform(2, 4) / spec.m_per_px
            a = rng.uniform(0, np.pi)
            c = np.array([rng.uniform(0, w), rng.uniform(0, h)])
            d = 0.5 * length * np.array([np.cos(a), np.sin(a)])
            p0, p1 = (c - d).astype(int), (c + d).astype(int)
            cv2.line(lab, (int(p0[0]), int(p0[1])), (int(p1[0]), int(p1[1])), int(rng.integers(1, 4)),
                     max(int(round(0.15 / spec.m_per_px)), 1))
        vb = gt.vehicles_2d
        keep = rng.random(len(vb)) >= nz.box_drop_p
        boxes = vb.boxes_xyxy[keep] + rng.normal(0, nz.box_std_px, (int(keep.sum()), 4)).astype(np.float32)
        kp = vb.contact_uv[keep] + rng.normal(0, nz.box_std_px, (int(keep.sum()), 2)).astype(np.float32)
        vb2 = VehicleBoxes(boxes, vb.scores[keep], vb.camera[keep], vb.track_id[keep], vb.parked[keep], kp)
        return BevMasks.from_labels(lab.astype(np.uint8)), vb2, {}


class NetPerception:
    """The shipped LineMarkNet through onnxruntime (:class:`linemark.net.runtime.LineMarkRuntime`), and the contact
    key-point refiner after it (:class:`linemark.net.keypoint_refiner.KeypointRefiner`).

    The masks the fitting reads are the network's **plain argmax**, also for a model with a calibration
    (``linemark calibrate``): the calibrated labels are fitted for the pixel IoU and paint the lines thinner,
    which breaks faint lines into pieces and costs the filtered lines' error reduction
    (``docs/evaluation.md``, session 17). ``calibrated_masks=True`` (``linemark eval --calibrated-masks``)
    uses the calibrated labels instead, for comparison.

    ``refiner``: ``"auto"`` (default) the shipped refiner with the shipped network, none with another model;
    a path (or a :class:`~linemark.net.keypoint_refiner.KeypointRefiner`) that refiner; None none. With a
    refiner the parked boxes' key points are re-read in the full-resolution views (its time is part of
    ``postprocess``), and the key-point calibrations (``keypoint_std_m``, ``keypoint_bias_share``,
    ``contact_angled_outward_m``) are the refiner's sidecar's, measured with it (those it lacks: the network's).
    The refiner picks its boxes by their ground position, so a :class:`Pipeline` gives it the rig
    (:meth:`bind_rig`); without one it refines every parked box."""

    name = "net"
    needs_images = True

    def __init__(self, runtime=None, score_threshold: float = 0.3, calibrated_masks: bool = False,
                 refiner="auto") -> None:
        if runtime is None:
            from linemark.net.runtime import LineMarkRuntime
            runtime = LineMarkRuntime.load(None)
        self.runtime = runtime
        self.refiner = resolve_refiner(refiner, runtime)
        self.rig: Rig | None = None
        for name in ("keypoint_std_m", "keypoint_bias_share", "contact_angled_outward_m", "keypoint_spread_std",
                     "contact_refined_outward_m"):
            # measured per model (its sidecar), with a refiner measured with it (the refiner's sidecar)
            v = getattr(self.refiner, name, None) if self.refiner is not None else None
            setattr(self, name, v if v is not None else getattr(runtime, name, None))
        self.score_threshold = score_threshold
        self.calibrated_masks = calibrated_masks

    def bind_rig(self, rig: Rig | None) -> None:
        """The rig whose IPM picks the boxes the refiner reads (the pipeline's)."""
        self.rig = rig

    def network(self, frame, bev):
        """The network alone -> (masks, vehicles, stage times ms)."""
        if bev is None:
            raise ConfigError(f"frame {frame.index}: perception 'net' needs the stitched BEV (images missing)")
        out = self.runtime.infer(frame.images_list(), bev, score_threshold=self.score_threshold,
                                 calibrated=self.calibrated_masks)
        return out.masks, out.vehicles, dict(out.timings_ms)

    def refine(self, frame, vehicles: VehicleBoxes, timings: dict[str, float]) -> tuple[VehicleBoxes, dict[str, float]]:
        """``vehicles`` with the refiner's key points (unchanged without a refiner); its time is added to the
        ``postprocess`` entry of ``timings`` (a new dict)."""
        if self.refiner is None or not len(vehicles):
            return vehicles, timings
        vehicles, ms = self.refiner.refine(frame.images_list(), vehicles, self.rig)
        t = dict(timings)
        t["postprocess"] = float(t.get("postprocess", 0.0)) + ms
        return vehicles, t

    def __call__(self, frame, bev, spec):
        masks, vehicles, timings = self.network(frame, bev)
        vehicles, timings = self.refine(frame, vehicles, timings)
        return masks, vehicles, timings


def resolve_refiner(refiner, runtime):
    """``NetPerception``'s ``refiner`` argument (``"auto"``, ``"none"``, None, a path or a KeypointRefiner) -> a
    KeypointRefiner or None, for the network ``runtime`` (``"auto"``: the shipped refiner only with the shipped
    network). Resolve once and pass the result on to load the refiner once for many perceptions."""
    if refiner is None or refiner == "none":
        return None
    from linemark.net.keypoint_refiner import SHIPPED_REFINER, KeypointRefiner

    if isinstance(refiner, KeypointRefiner):
        return refiner
    if refiner == "auto":
        from linemark.net.runtime import resolve_model_path

        shipped = resolve_model_path(None).resolve()
        path = getattr(runtime, "path", None)
        if path is None or Path(path).resolve() != shipped or not SHIPPED_REFINER.is_file():
            return None
        return KeypointRefiner.load(SHIPPED_REFINER)
    return KeypointRefiner.load(refiner)


def make_perception(name: str, seed: int = 0, score_threshold: float = 0.3, model: str | None = None,
                    refiner="auto") -> Perception:
    """'net' | 'gt' | 'gt-noisy' -> a perception stage (``model``: the network, default the shipped one;
    ``refiner``: its key-point refiner, see :class:`NetPerception`)."""
    if name == "gt":
        return GtPerception()
    if name == "gt-noisy":
        return NoisyGtPerception(seed)
    if name == "net":
        if model is not None:
            from linemark.net.runtime import LineMarkRuntime
            return NetPerception(LineMarkRuntime.load(model), score_threshold=score_threshold, refiner=refiner)
        return NetPerception(score_threshold=score_threshold, refiner=refiner)
    raise ConfigError(f"perception: field 'perception' is {name!r}, expected one of {', '.join(PERCEPTIONS)}")


@dataclass(frozen=True)
class BoundaryRule:
    """The fitting stage's boundary-line rule as a picklable callable: parked cars (K, 2) ego m and,
    optionally, their variances (K,) m^2 (the row's offset is then their inverse-variance weighted mean) ->
    :class:`LineDetections` of the boundary lines (``LineTracker.step``'s ``boundary_rule``: it draws
    the published boundary lines through the filtered cars)."""

    spec: BevSpec
    half_width_m: float
    fitting: FittingConfig

    def __call__(self, cars_m: np.ndarray, var_m2: np.ndarray | None = None) -> LineDetections:
        return boundary_detections(cars_m, self.spec, self.half_width_m, self.fitting, var_m2)


@dataclass(frozen=True)
class FitStage:
    """The fitting stage's output (:meth:`Pipeline.fit_stage`): ``cars_m`` (K, 2) ego m, the parked cars the
    boundary line is drawn through (after the contact-shadow refinement where it ran); ``cars_var_m2`` (K,) m^2
    their variances (None without ``keypoint_std_m``); ``keypoints_m`` (K, 2) ego m, the same cars' key points
    before the refinement (equal to ``cars_m`` where it moved none); all three None without a rig; ``raw``: the
    raw fitted lines."""

    cars_m: np.ndarray | None
    cars_var_m2: np.ndarray | None
    keypoints_m: np.ndarray | None
    raw: LineDetections


def resolve_config(config: PipelineConfig, perception) -> PipelineConfig:
    """``config`` with the perception's calibrations of its vehicle key points where it leaves them None: its
    ground noise per camera (``FittingConfig.keypoint_std_m``), the share of that noise that is a bias of the
    car (``BackendConfig.car_bias_share``) and the angled-row shifts of the contact refinement
    (``FittingConfig.contact_angled_outward_m``, and ``contact_refined_outward_m`` for a key-point refiner's cars). A network has them in its sidecar (``linemark.net.sidecar``);
    ground truth has none. A value the perception lacks stays None, which the stages read as 0 (no bias share,
    no shift) and, for the noise, as exact key points. A value set in ``config`` always wins."""
    fit: dict = {}
    std = getattr(perception, "keypoint_std_m", None)
    if config.fitting.keypoint_std_m is None and std is not None:
        fit["keypoint_std_m"] = tuple(std)
    spread = getattr(perception, "keypoint_spread_std", None)
    if config.fitting.keypoint_spread_std is None and spread is not None:
        fit["keypoint_spread_std"] = tuple(tuple(t) for t in spread)
    for name in ("contact_angled_outward_m", "contact_refined_outward_m"):
        shift = getattr(perception, name, None)
        if getattr(config.fitting, name) is None and shift is not None:
            fit[name] = float(shift)
    share = getattr(perception, "keypoint_bias_share", None)
    if fit:
        config = dataclasses.replace(config, fitting=dataclasses.replace(config.fitting, **fit))
    if config.backend.car_bias_share is None and share is not None:
        config = dataclasses.replace(config, backend=dataclasses.replace(config.backend, car_bias_share=float(share)))
    return config


class Pipeline:
    """Stateful per-sequence pipeline (the backend remembers tracks across :meth:`process` calls)."""

    def __init__(self, rig: Rig, bev_spec: BevSpec, config: PipelineConfig = PipelineConfig(),
                 perception: Perception | None = None) -> None:
        self.rig = rig
        self.bev_spec = bev_spec
        self.perception = perception if perception is not None else NetPerception(score_threshold=config.score_threshold)
        bind = getattr(self.perception, "bind_rig", None)
        if bind is not None and rig is not None:
            bind(rig)
        config = resolve_config(config, self.perception)
        self.config = config
        self.tracker = LineTracker(bev_spec, config.backend)
        self.boundary_rule = BoundaryRule(bev_spec, rig.footprint.width_m / 2, config.fitting) if rig is not None else None
        self._stitcher = None
        # the aisle angle seen so far: a running mean of the frames' aisle angles (world yaw) as a doubled-angle
        # vector (FittingConfig.aisle_prior_memory), and the last one in its own ego frame (no odometry)
        self._aisle_world_z: complex | None = None
        self._aisle_ego: float | None = None

    def reset(self) -> None:
        """Forget the backend's tracks and the aisle prior (start of a new sequence)."""
        self.tracker.reset()
        self._aisle_world_z = self._aisle_ego = None

    def _aisle_prior(self, T_world_ego) -> float | None:
        """The aisle angle seen so far carried into this ego frame by odometry (rad, mod pi): the parking lines'
        traversal prior, and the pick among lane / median lines that disagree (``fit.aisle_angle``)."""
        z = self._aisle_world_z
        if z is not None and abs(z) > 0 and T_world_ego is not None and np.all(np.isfinite(T_world_ego)):
            return float(math.atan2(z.imag, z.real) / 2 - math.atan2(T_world_ego[1, 0], T_world_ego[0, 0]))
        return self._aisle_ego

    def _remember_aisle(self, raw, T_world_ego, prior_rad: float | None = None) -> None:
        """Fold this frame's aisle angle (its lane / median lines', chosen with ``prior_rad``) into the prior. The
        lot's aisles keep their world angle while the ego turns, so the prior is kept in the world frame, as a
        running mean that one frame moves by a share ``1 - aisle_prior_memory``: a false line along an angled
        row's divider, alone in a frame, does not carry the next frames' pick with it."""
        fc = self.config.fitting
        h = aisle_heading_of(raw, prior_rad, fc.aisle_clusters_deg)
        if h is None:
            return
        self._aisle_ego = h
        if T_world_ego is not None and np.all(np.isfinite(T_world_ego)):
            a = 2.0 * (h + math.atan2(T_world_ego[1, 0], T_world_ego[0, 0]))
            z = self._aisle_world_z
            if z is not None and abs(z) > 0 and fc.aisle_prior_memory > 0:
                # lines across the prior (more than 45 deg off it: a cross aisle's, or the turning aisle's the ego
                # drives along at the lot's end) confirm the grid, not a new aisle angle: taken as the angle 90 deg
                # from theirs. Doubled, they are opposite the prior, and the running mean of the two would cancel
                # (to a short vector at an angle of neither, which then drops every true line as off the grid)
                gap = (a - math.atan2(z.imag, z.real) + math.pi) % (2.0 * math.pi) - math.pi
                if abs(gap) > math.pi / 2:
                    a -= math.copysign(math.pi, gap)
            new = complex(math.cos(a), math.sin(a))
            self._aisle_world_z = new if z is None else fc.aisle_prior_memory * z + (1.0 - fc.aisle_prior_memory) * new

    @property
    def stitcher(self):
        if self._stitcher is None:
            from linemark.geometry.stitch import Stitcher
            self._stitcher = Stitcher(self.rig, self.bev_spec)
        return self._stitcher

    def fit_stage(self, masks: BevMasks, vehicles: VehicleBoxes, aisle_prior_rad: float | None,
                  bev: np.ndarray | None = None) -> FitStage:
        """The fitting stage -> :class:`FitStage`: the parked cars (:func:`~linemark.fitting.boundary.parked_cars`),
        their variances and key points, and the raw fitted lines. ``bev`` (H, W, 3) uint8, the stitched BEV of the
        frame: with ``contact_ratio`` and a key-point noise model, the cars' lateral positions are refined by their
        contact shadows in it (:func:`~linemark.fitting.contact.refine_by_contact`); None skips that.
        A pure function of its arguments and ``config.fitting`` (the pipeline's state enters only as
        ``aisle_prior_rad``): two pipelines that differ only in the backend may share its output."""
        fc = self.config.fitting
        cars, var, refined = parked_cars(vehicles, self.rig, fc, with_refined=True) if self.rig is not None else (None, None, None)
        keys = cars
        painted = None
        if bev is not None and cars is not None and len(cars) and fc.keypoint_std_m is not None and moves_any(fc, refined):
            # the painted lines first: their aisle angle is the one the rows' lean is read against
            if masks.labels.shape == self.bev_spec.shape:
                painted = fit_painted(masks.labels, fc, self.bev_spec.m_per_px, aisle_prior_rad)
            cars, var, _ = refine_by_contact(cars, var, bev, masks.labels, self.bev_spec, self.rig.footprint.width_m / 2, fc,
                                             None if painted is None else
                                             painted_aisle_heading(painted, aisle_prior_rad, fc.aisle_clusters_deg),
                                             fixed=refined)
        raw = fit_frame(masks, vehicles, self.rig, self.bev_spec, fc, aisle_prior_rad, cars_m=cars,
                        cars_var_m2=var, painted=painted)
        return FitStage(cars, var, keys, raw)

    def process(self, frame, decode_ms: float = 0.0) -> FrameResult:
        """One frame (``linemark.data.sequence.Frame``) -> :class:`FrameResult` with per-stage times."""
        ms = {"decode": float(decode_ms)}
        t = time.perf_counter()
        bev = None
        want_bev = self.perception.needs_images or self.config.stitch
        if want_bev and frame.images:
            bev = self.stitcher.stitch(frame.images_list())
            ms["stitch"] = (time.perf_counter() - t) * 1e3
        else:
            ms["stitch"] = 0.0  # skipped: no time, not the few microseconds of the test
        t = time.perf_counter()
        masks, vehicles, pt = self.perception(frame, bev, self.bev_spec)
        total = (time.perf_counter() - t) * 1e3
        for k in ("preprocess", "inference", "postprocess"):
            ms[k] = float(pt.get(k, 0.0))
        if not pt:
            ms["inference"] = total
        t = time.perf_counter()
        prior = self._aisle_prior(frame.T_world_ego)
        fs = self.fit_stage(masks, vehicles, prior, bev)
        cars, cars_var, raw = fs.cars_m, fs.cars_var_m2, fs.raw
        self._remember_aisle(raw, frame.T_world_ego, prior)
        ms["fitting"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        events: tuple[str, ...] = ()
        if self.config.filtering:
            out = self.tracker.step(raw, frame.T_world_ego, frame.timestamp_s, cars_m=cars, boundary_rule=self.boundary_rule,
                                    cars_var_m2=cars_var)
            raw, filtered, events = out.raw, out.filtered, out.events
        else:
            filtered = raw
        ms["backend"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        res = FrameResult(frame.index, frame.timestamp_s, bev, masks, vehicles, raw, filtered, ms,
                          frame.T_world_ego, events, self.config.filtering, frame.gt, cars_m=cars,
                          cars_var_m2=cars_var, keypoints_m=fs.keypoints_m)
        ms["publish"] = (time.perf_counter() - t) * 1e3
        return res


def _frame_without_images(seq, i: int):
    from linemark.data.sequence import Frame
    return Frame(i, float(seq.timestamps_s[i]), {}, seq.pose(i), seq.ground_truth(i))


def run_sequence(pipe: Pipeline, seq, frames: list[int] | None = None, progress: bool = True,
                 desc: str = "frames") -> Iterator[FrameResult]:
    """Process ``frames`` (default: all) of an opened ``Sequence`` in order, timing the decode stage.
    Frames whose images cannot be read are skipped (the backend sees a time gap). Images are not
    decoded when neither the perception nor the config needs them."""
    from tqdm import tqdm

    from linemark.errors import LineMarkError

    idx = list(range(len(seq))) if frames is None else list(frames)
    need_images = pipe.perception.needs_images or pipe.config.stitch
    for i in tqdm(idx, desc=desc, unit="frame", disable=not progress, leave=False):
        t = time.perf_counter()
        try:
            frame = seq[i] if need_images else _frame_without_images(seq, i)
        except LineMarkError:
            continue
        yield pipe.process(frame, decode_ms=(time.perf_counter() - t) * 1e3)

"""What the worker runs per frame: the library's :class:`linemark.pipeline.Pipeline` (perception
'net' when the shipped ONNX model is present, else the ground-truth oracle 'gt'), adapted into the
small :class:`StudioResult` the views draw (no probabilities kept: labels only, to keep the cache small).

Per frame the work is split in two so that the worker can overlap frames (see ``worker.py``):

* :meth:`PipelineRunner.prepare` -- the *stateless* perception stage (the network, or the oracle) on the
  frame's images and the BEV the source stitched once for display and network alike. It may run
  ahead, in another thread, for the next frame;
* :meth:`PipelineRunner.process` -- ``Pipeline.process`` (fitting with the aisle prior, the stateful
  backend), in frame order, handed that perception output through :class:`_PreparedPerception`.

The outputs are those of a plain ``Pipeline(rig, spec, config, perception).process(frame)``: the same
perception object gets the same inputs (the source's stitcher is the pipeline's default ``Stitcher``),
only where and when it runs differs (``tests/studio/test_tools.py`` checks the equality).

Perception objects (and the ONNX session) are shared by all runners of the process: a parameter
change no longer reloads the model. The studio's onnxruntime session runs each graph on two intra-op
threads (``ORT_THREADS``) with spinning off, and it is ``exclusive`` (one graph at a time; decoding,
stitching and post-processing of the next frames still overlap in the prepare threads). One thread per
graph costs less CPU per frame (the split work and its hand-offs cost about a quarter more), but while
playing, the studio shares the two cores with the browser, which takes whatever CPU is left: with two
threads the graph gets its share of both cores and the studio plays faster. Measured with
``benchmarks/bench_studio.py --perception net``, runs interleaved on one machine (session 7): 11.2, 12.2,
12.6, 12.4, 10.0 frames/s with two threads against 8.4, 10.5, 12.2, 8.9, 9.9 with one. Spinning on (the
pool busy-waits between its parts) burned 43-47 ms of CPU per frame and played at 7.6-7.7 frames/s.
Thread count, spinning and exclusivity do not change a result.

If ``linemark.pipeline`` is not importable, a fallback runs the library's line fitting on the
ground-truth mask and boxes (no filtering); the UI says which one is live.
"""

from __future__ import annotations

import functools
import importlib
import logging
import threading
import time
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace

import numpy as np

from linemark.structures import LineDetections, VehicleBoxes

log = logging.getLogger("linemark_studio.runner")


@dataclass(frozen=True)
class StudioParams:
    """The pipeline parameters the studio exposes (mapped onto ``PipelineConfig``).

    ``sigma_threshold`` (BEV px): lines with inconsistency above it are rejected (paper eq. 10);
    ``lambdas``: weights of the centre, intercept and slope terms of sigma (paper: 1, 1, 1);
    ``scan_interval_px``: rows between scan lines (Algorithm 1); ``score_threshold``: minimum vehicle
    box score; ``filtering``: the Kalman backend on/off; ``perception``: 'auto' (the shipped network if
    its file exists, else 'gt'), 'net', 'gt' (ground-truth oracle) or 'gt-noisy' (oracle + seeded noise).
    """

    sigma_threshold: float = 8.0
    lambdas: tuple[float, float, float] = (1.0, 1.0, 1.0)
    scan_interval_px: int = 4
    score_threshold: float = 0.3
    filtering: bool = True
    perception: str = "auto"

    def first_affected_frame(self, new: StudioParams) -> int:
        """The first frame whose result changes under ``new``: the backend is stateful, so any change
        that reaches it (all of these do) invalidates from frame 0."""
        return 0 if new != self else 1 << 30

    def label(self) -> str:
        f = "filter on" if self.filtering else "filter off"
        return (f"{f}, sigma<{self.sigma_threshold:g}, lambda={'/'.join(f'{x:g}' for x in self.lambdas)}, "
                f"scan {self.scan_interval_px}px, score>{self.score_threshold:g}")


@dataclass(frozen=True)
class StudioResult:
    """One frame's pipeline output as the views need it.

    ``bev``: (H, W, 3) uint8 or None (then the source's stitched BEV is shown); ``mask_labels``:
    (H, W) uint8 mask class ids or None; ``vehicles``: boxes on the fisheye views; ``raw_lines`` /
    ``filtered_lines``: :class:`LineDetections` (filtered carry ``sigma``, ``track_id``, ``accepted``);
    ``stage_ms``: measured stage times; ``perception``: which perception produced it; ``cars_m``:
    (K, 2) ego metres, the parked cars the boundary line is drawn through (None when not known); ``keypoints_m``:
    (K, 2) the same cars' key points before the contact-shadow refinement moved them (None when not known).
    """

    index: int
    bev: np.ndarray | None
    mask_labels: np.ndarray | None
    vehicles: VehicleBoxes
    raw_lines: LineDetections
    filtered_lines: LineDetections
    stage_ms: dict[str, float]
    error: str | None = None
    perception: str = ""
    cars_m: np.ndarray | None = None
    keypoints_m: np.ndarray | None = None

    @classmethod
    def failed(cls, index: int, error: str) -> StudioResult:
        return cls(index, None, None, VehicleBoxes.empty(), LineDetections.empty(), LineDetections.empty(), {}, error)

    @property
    def max_sigma(self) -> float:
        s = self.filtered_lines.sigma
        s = s[np.isfinite(s)]
        return float(s.max()) if len(s) else float("nan")

    @property
    def num_rejected(self) -> int:
        return int((~self.filtered_lines.accepted).sum())


def _pipeline_module():
    try:
        return importlib.import_module("linemark.pipeline")
    except ImportError:
        return None


def _net_available() -> bool:
    """True when the shipped ONNX model file exists (then perception 'auto' means 'net')."""
    try:
        from linemark.net.runtime import resolve_model_path

        return resolve_model_path(None).is_file()
    except Exception:
        return False


def resolve_perception(choice: str) -> str:
    if choice in ("net", "gt", "gt-noisy"):
        return choice
    return "net" if _net_available() else "gt"


ORT_THREADS = 2  # intra-op threads per graph (outputs equal those of one thread; see the module docstring)
GRAPH_EXCLUSIVE = True  # one graph at a time; the prepare threads still decode, stitch and post-process side by side
_shared_lock = threading.Lock()
_shared_perceptions: dict[tuple, object] = {}


def _studio_runtime(model=None):
    """The network runtime with onnxruntime's intra-op spinning off (same graph, same threads, same
    outputs; no busy-waiting thread competing with the studio's own threads)."""
    from linemark.net.runtime import LineMarkRuntime

    return LineMarkRuntime.load(model, threads=ORT_THREADS, spinning=False, exclusive=GRAPH_EXCLUSIVE)


def _model_stamp() -> tuple:
    """(mtime, size) of the shipped model file: a model replaced on disk is loaded by the next runner."""
    try:
        from linemark.net.runtime import resolve_model_path

        st = resolve_model_path(None).stat()
        return (st.st_mtime_ns, st.st_size)
    except Exception:
        return ()


def shared_perception(mod, name: str, score_threshold: float):
    """One perception stage per (perception, score threshold, model file) for the whole process. All
    of them are stateless per frame (the noisy oracle is seeded by the frame index); the ONNX session
    is thread-safe, so runs A and B and the prepare threads share it."""
    key = (name, float(score_threshold), _model_stamp() if name == "net" else ())
    with _shared_lock:
        p = _shared_perceptions.get(key)
        if p is None:
            if name == "net":
                p = mod.NetPerception(_studio_runtime(), score_threshold=score_threshold)
            else:
                p = mod.make_perception(name, score_threshold=score_threshold)
            _shared_perceptions[key] = p
        return p


@dataclass(frozen=True)
class Prepared:
    """The perception output of frame ``index`` (what ``Perception.__call__`` returns) and the key of
    the perception that made it. ``fits``: the fitting stage's outputs on it, by (fitting config, aisle
    prior): runs that share the perception and the fitting parameters (A and B differ by default only in
    the backend) fit each frame once (:class:`_SharedFitPipeline`)."""

    index: int
    key: tuple
    masks: object
    vehicles: object
    timings_ms: dict
    fits: dict = field(default_factory=dict, compare=False, repr=False)
    bev: object = field(default=None, compare=False, repr=False)   # the source's BEV it was made on (the fitting reads it)


class _PreparedPerception:
    """What the studio's ``Pipeline`` calls as its perception stage: the prepared output of the frame
    being processed. ``needs_images`` is False so that the pipeline does not stitch a second BEV: the
    runner prepared the perception on the source's BEV (the same ``Stitcher`` and inputs)."""

    needs_images = False

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        # its key-point calibrations (linemark.pipeline.resolve_config)
        self.keypoint_std_m = getattr(inner, "keypoint_std_m", None)
        self.keypoint_bias_share = getattr(inner, "keypoint_bias_share", None)
        self.contact_angled_outward_m = getattr(inner, "contact_angled_outward_m", None)
        self.next: Prepared | None = None
        self.current: Prepared | None = None  # the one being processed (its fitting memo)

    def bind_rig(self, rig) -> None:
        """The pipeline's rig, for the wrapped perception (its key-point refiner picks its boxes on the ground)."""
        bind = getattr(self.inner, "bind_rig", None)
        if bind is not None:
            bind(rig)

    def __call__(self, frame, bev, spec):
        p, self.next = self.next, None
        if p is None or p.index != frame.index:
            raise RuntimeError(f"frame {frame.index}: no prepared perception output")
        self.current = p
        return p.masks, p.vehicles, p.timings_ms


@functools.cache
def _shared_fit_pipeline(mod):
    """``mod.Pipeline`` whose fitting stage is computed once per prepared perception output and fitting
    input: ``Pipeline.fit_stage`` is a pure function of (masks, vehicles, fitting config, aisle prior, and the
    frame's BEV, which a prepared output carries),
    so a run that meets a :class:`Prepared` another run has fitted with the same config and prior
    gets that run's output (the same objects; nothing downstream writes into them)."""

    class _SharedFitPipeline(mod.Pipeline):
        def fit_stage(self, masks, vehicles, aisle_prior_rad, bev=None):
            p = getattr(self.perception, "current", None)
            if p is None or p.masks is not masks:
                return super().fit_stage(masks, vehicles, aisle_prior_rad, bev)
            if bev is None:        # (the studio's pipeline does not stitch: the source's BEV, as the perception saw it)
                bev = p.bev
            key = (self.config.fitting, aisle_prior_rad)      # (the BEV is the prepared frame's own)
            out = p.fits.get(key)
            if out is None:
                out = p.fits[key] = super().fit_stage(masks, vehicles, aisle_prior_rad, bev)
            return out

    return _SharedFitPipeline


def make_pipeline_config(mod, params: StudioParams):
    """StudioParams -> the library's ``PipelineConfig`` (fitting, backend, filtering, score threshold)."""
    from linemark.backend import BackendConfig
    from linemark.fitting import FittingConfig

    l1, l2, l3 = params.lambdas
    backend = BackendConfig(lambda_center=l1, lambda_intercept=l2, lambda_slope=l3,
                            sigma_threshold=params.sigma_threshold)
    return mod.PipelineConfig(fitting=FittingConfig(scan_interval_px=int(params.scan_interval_px)), backend=backend,
                              filtering=params.filtering, score_threshold=params.score_threshold,
                              stitch=False)


class PipelineRunner:
    """One run's stateful pipeline: ``process(frame_data) -> StudioResult``, frames in order."""

    def __init__(self, source, params: StudioParams):
        self.source = source
        self.params = params
        self.perception = resolve_perception(params.perception)
        self._mod = _pipeline_module()
        self._pipe = None
        self._shadow = None
        self._perception = None
        self.perception_key: tuple | None = None  # equal keys: interchangeable prepare() outputs
        if self._mod is not None:
            cfg = make_pipeline_config(self._mod, params)
            self._perception = shared_perception(self._mod, self.perception, params.score_threshold)
            self.perception_key = (self.perception, float(params.score_threshold), id(self._perception))
            self._stage = _PreparedPerception(self._perception)
            self._pipe = _shared_fit_pipeline(self._mod)(source.rig, source.bev_spec, config=cfg, perception=self._stage)
            if not params.filtering:
                # Filtering off publishes the raw fits; a shadow tracker still measures their sigma
                # (never acting on it) so that Compare can plot sigma for both runs.
                from linemark.backend import LineTracker

                self._shadow = LineTracker(source.bev_spec, self._pipe.config.backend)   # (resolved)
        else:
            from linemark.fitting import FittingConfig

            self._fit_cfg = FittingConfig(scan_interval_px=params.scan_interval_px,
                                          boundary_min_score=params.score_threshold)
            self.perception = "gt (fitting only: linemark.pipeline not available)"

    @property
    def kind(self) -> str:
        return "pipeline" if self._pipe is not None else "fitting-only"

    @property
    def can_prepare(self) -> bool:
        return self._pipe is not None

    @staticmethod
    def _frame(fd):
        from linemark.data.sequence import Frame

        return Frame(fd.index, fd.timestamp_s, fd.images or {}, fd.T_world_ego, fd.gt)

    def prepare(self, fd) -> Prepared:
        """The perception stage of frame ``fd`` (stateless: any thread, any order). A perception
        error (``LineMarkError``) propagates, as it would from ``Pipeline.process``."""
        t0 = time.perf_counter()
        masks, vehicles, pt = self._perception(self._frame(fd), fd.bev, self.source.bev_spec)
        pt = dict(pt) if pt else {"inference": (time.perf_counter() - t0) * 1e3}  # as Pipeline.process times it
        return Prepared(fd.index, self.perception_key, masks, vehicles, pt, bev=fd.bev)

    def process(self, fd, prepared: Prepared | None = None) -> StudioResult:
        """The frame through ``Pipeline.process`` (frames in order); ``prepared``: its perception output
        from :meth:`prepare` (computed here when None or made by another perception)."""
        if fd.error:
            return StudioResult.failed(fd.index, fd.error)
        if self._pipe is not None:
            if prepared is None or prepared.index != fd.index or prepared.key != self.perception_key:
                prepared = self.prepare(fd)
            self._stage.next = prepared
            r = self._pipe.process(self._frame(fd), decode_ms=fd.decode_ms)
            filtered = r.filtered_lines
            if self._shadow is not None and len(r.raw_lines):
                shadow = self._shadow.step(r.raw_lines, fd.T_world_ego, fd.timestamp_s, cars_m=getattr(r, "cars_m", None),
                                           boundary_rule=getattr(self._pipe, "boundary_rule", None)).raw
                if len(shadow) == len(filtered):
                    filtered = dc_replace(filtered, sigma=shadow.sigma)
            masks = getattr(r, "masks", None)
            return StudioResult(
                index=fd.index, bev=getattr(r, "bev", None),  # None: the source's BEV (the one perceived)
                mask_labels=None if masks is None else np.asarray(masks.labels, np.uint8),
                vehicles=r.vehicles if r.vehicles is not None else VehicleBoxes.empty(),
                raw_lines=r.raw_lines if r.raw_lines is not None else LineDetections.empty(),
                filtered_lines=filtered if filtered is not None else LineDetections.empty(),
                stage_ms=self._stages(r.stage_ms, fd), perception=self.perception,
                cars_m=getattr(r, "cars_m", None), keypoints_m=getattr(r, "keypoints_m", None))
        return self._fallback(fd)

    @staticmethod
    def _stages(stage_ms: dict, fd) -> dict[str, float]:
        """The pipeline's stage times; the studio stitches the BEV once, in the source, for the display
        and the perception alike, so that time is reported as the stitch stage."""
        ms = dict(stage_ms or {})
        if fd.stitch_ms:  # the pipeline's own entry only times its skipped stitch (config stitch=False)
            ms["stitch"] = float(fd.stitch_ms)
        return ms

    def _fallback(self, fd) -> StudioResult:
        from linemark.fitting import fit_frame
        from linemark.structures import BevMasks

        t0 = time.perf_counter()
        if fd.gt is None:
            return StudioResult.failed(fd.index, "no ground truth and no pipeline: nothing to run")
        masks = BevMasks.from_labels(fd.gt.bev_mask)
        veh = fd.gt.vehicles_2d
        t1 = time.perf_counter()
        lines = fit_frame(masks, veh, self.source.rig, self.source.bev_spec, self._fit_cfg)
        t2 = time.perf_counter()
        return StudioResult(fd.index, None, masks.labels, veh, lines, lines,
                            {"perception": (t1 - t0) * 1e3, "fitting": (t2 - t1) * 1e3}, perception=self.perception)


def make_runner(source, params: StudioParams) -> PipelineRunner:
    return PipelineRunner(source, params)

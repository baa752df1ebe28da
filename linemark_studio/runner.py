"""What the worker runs per frame: the library's :class:`linemark.pipeline.Pipeline` (perception
'net' when the shipped ONNX model is present, else the ground-truth oracle 'gt'), adapted into the
small :class:`StudioResult` the views draw (no probabilities kept: labels only, to keep the cache small).

If ``linemark.pipeline`` is not importable, a fallback runs the library's line fitting on the
ground-truth mask and boxes (no filtering); the UI says which one is live.
"""

from __future__ import annotations

import importlib
import logging
import time
from dataclasses import dataclass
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
    ``stage_ms``: measured stage times; ``perception``: which perception produced it.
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
        if self._mod is not None:
            cfg = make_pipeline_config(self._mod, params)
            perception = self._mod.make_perception(self.perception, score_threshold=params.score_threshold)
            self._pipe = self._mod.Pipeline(source.rig, source.bev_spec, config=cfg, perception=perception)
            if not params.filtering:
                # Filtering off publishes the raw fits; a shadow tracker still measures their sigma
                # (never acting on it) so that Compare can plot sigma for both runs.
                from linemark.backend import LineTracker

                self._shadow = LineTracker(source.bev_spec, cfg.backend)
        else:
            from linemark.fitting import FittingConfig

            self._fit_cfg = FittingConfig(scan_interval_px=params.scan_interval_px,
                                          boundary_min_score=params.score_threshold)
            self.perception = "gt (fitting only: linemark.pipeline not available)"

    @property
    def kind(self) -> str:
        return "pipeline" if self._pipe is not None else "fitting-only"

    def process(self, fd) -> StudioResult:
        if fd.error:
            return StudioResult.failed(fd.index, fd.error)
        if self._pipe is not None:
            from linemark.data.sequence import Frame

            frame = Frame(fd.index, fd.timestamp_s, fd.images or {}, fd.T_world_ego, fd.gt)
            r = self._pipe.process(frame, decode_ms=fd.decode_ms)
            filtered = r.filtered_lines
            if self._shadow is not None and len(r.raw_lines):
                shadow = self._shadow.step(r.raw_lines, fd.T_world_ego, fd.timestamp_s).raw
                if len(shadow) == len(filtered):
                    filtered = dc_replace(filtered, sigma=shadow.sigma)
            masks = getattr(r, "masks", None)
            return StudioResult(
                index=fd.index, bev=getattr(r, "bev", None),
                mask_labels=None if masks is None else np.asarray(masks.labels, np.uint8),
                vehicles=r.vehicles if r.vehicles is not None else VehicleBoxes.empty(),
                raw_lines=r.raw_lines if r.raw_lines is not None else LineDetections.empty(),
                filtered_lines=filtered if filtered is not None else LineDetections.empty(),
                stage_ms=self._stages(r.stage_ms, fd), perception=self.perception)
        return self._fallback(fd)

    @staticmethod
    def _stages(stage_ms: dict, fd) -> dict[str, float]:
        """The pipeline's stage times; the studio stitches the BEV itself when the pipeline does not
        (perception 'gt' needs no BEV), so that time is reported as the stitch stage."""
        ms = dict(stage_ms or {})
        if not ms.get("stitch") and fd.stitch_ms:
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

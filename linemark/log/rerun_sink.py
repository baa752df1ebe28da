"""Rerun sink: writes :class:`~linemark.results.FrameResult` s to a Rerun recording (``.rrd``).

The only library module that imports ``rerun``. It uses its own ``rr.RecordingStream`` (never the
global one), so other tools (the studio) can write their own recordings side by side.

Entity paths mirror the transform tree::

    world/ego                       Transform3D T_world_ego per frame (odometry)
    world/ego/cam_<name>            Transform3D T_ego_cam (static, logged once)
    world/ego/footprint             the ego box (static)
    world/ego/lines/{raw,filtered}  LineStrips3D in ego metres
    bev/image, bev/mask             the stitched BEV and the segmentation (SegmentationImage)
    bev/lines/{raw,filtered}        LineStrips2D in BEV pixels
    cameras/<name>/image, /boxes    fisheye images (half size, JPEG) and vehicle boxes
    plots/sigma/<type>_<track>      sigma of the detection matched to each track
    plots/accepted/<type>_<track>   1 accepted, 0 rejected/coasting
    plots/dC0/{raw,filtered}/<type>_<gt id>, plots/dC1/...   slope / intercept errors against ground truth

Everything per frame is on the ``frame`` sequence timeline (and ``time``, the capture time).
The blueprint (:func:`build_blueprint`) opens on the BEV and the time-series plots.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from linemark.data.visibility import PaintVisibility
from linemark.eval.matching import MatchRule, frame_segments, match_frame
from linemark.eval.metrics import pair_param_errors
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, Rig
from linemark.landmarks import LandmarkType, MaskClass
from linemark.results import FrameResult
from linemark.structures import LineDetections

TYPE_COLOURS = {LandmarkType.PARKING: (80, 160, 255), LandmarkType.LANE: (255, 255, 255),
                LandmarkType.MEDIAN: (255, 210, 0), LandmarkType.VEHICLE_BOUNDARY: (255, 60, 60)}
MASK_COLOURS = {MaskClass.BACKGROUND: (0, 0, 0), MaskClass.PARKING: (80, 160, 255), MaskClass.LANE: (230, 230, 230),
                MaskClass.MEDIAN: (255, 210, 0)}


def build_blueprint() -> rrb.Blueprint:
    """The one place the layout is defined: BEV + 3D on the left, the time series on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial2DView(origin="bev", name="BEV"),
                         rrb.Spatial3DView(origin="world", name="ego (3D)")),
            rrb.Vertical(rrb.TimeSeriesView(origin="plots/sigma", name="sigma per track"),
                         rrb.TimeSeriesView(origin="plots/accepted", name="accepted (1) / rejected (0)"),
                         rrb.TimeSeriesView(origin="plots/dC0", name="slope error dC0 (px/px), raw vs filtered"),
                         rrb.TimeSeriesView(origin="plots/dC1", name="intercept error dC1 (px), raw vs filtered")),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def _strips_bev(lines: LineDetections, spec: BevSpec) -> list[np.ndarray]:
    return [spec.ego_to_bev_px(lines.extent_m[i]).astype(np.float32) for i in range(len(lines))]


def _strips_ego(lines: LineDetections) -> list[np.ndarray]:
    return [np.c_[lines.extent_m[i], np.zeros(2)].astype(np.float32) for i in range(len(lines))]


def _colours(lines: LineDetections) -> list[tuple[int, int, int]]:
    return [TYPE_COLOURS[LandmarkType(int(t))] for t in lines.type]


class RerunSink:
    """Logs results to ``path`` (.rrd). Use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | Path, rig: Rig, spec: BevSpec, application_id: str = "linemark",
                 recording_id: str | None = None, log_images: bool = True, rule: MatchRule | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rig, self.spec, self.log_images, self.rule = rig, spec, log_images, rule or MatchRule()
        self._visibility = None
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.rec.save(str(self.path), default_blueprint=build_blueprint())
        self._log_static()

    def _log_static(self) -> None:
        r = self.rec
        r.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for cam in self.rig:
            T = cam.T_ego_cam
            r.log(f"world/ego/cam_{cam.name.value}", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
        fp = self.rig.footprint
        r.log("world/ego/footprint", rr.Boxes3D(half_sizes=[[fp.length_m / 2, fp.width_m / 2, 0.7]],
                                                 centers=[[0, 0, 0.7]], colors=[(120, 120, 120)]), static=True)
        r.log("bev/mask", rr.AnnotationContext([(int(m), m.name.lower(), MASK_COLOURS[m]) for m in MaskClass]), static=True)

    def log_frame(self, res: FrameResult, images: list[np.ndarray] | None = None) -> None:
        """Log one result (and, optionally, the four fisheye images in CAMERA_ORDER)."""
        r = self.rec
        r.set_time("frame", sequence=int(res.index))
        r.set_time("time", duration=float(res.timestamp_s))
        if res.T_world_ego is not None:
            T = res.T_world_ego
            r.log("world/ego", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        if res.bev is not None:
            r.log("bev/image", rr.Image(res.bev).compress(jpeg_quality=80))
        r.log("bev/mask", rr.SegmentationImage(res.masks.labels))
        for kind, lines in (("raw", res.raw_lines), ("filtered", res.filtered_lines)):
            labels = [f"{LandmarkType(int(t)).slug} #{k}" for t, k in zip(lines.type, lines.track_id, strict=True)]
            r.log(f"bev/lines/{kind}", rr.LineStrips2D(_strips_bev(lines, self.spec), colors=_colours(lines),
                                                       labels=labels, radii=2.0 if kind == "filtered" else 1.0))
            r.log(f"world/ego/lines/{kind}", rr.LineStrips3D(_strips_ego(lines), colors=_colours(lines)))
        if images is not None and self.log_images:
            for ci, cam in enumerate(CAMERA_ORDER):
                img = images[ci]
                small = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
                r.log(f"cameras/{cam.value}/image", rr.Image(small).compress(jpeg_quality=75))
        for ci, cam in enumerate(CAMERA_ORDER):
            b = res.vehicles.boxes_xyxy[res.vehicles.camera == ci] / (2.0 if self.log_images else 1.0)
            r.log(f"cameras/{cam.value}/boxes", rr.Boxes2D(array=b, array_format=rr.Box2DFormat.XYXY))
        self._log_scalars(res)

    def _log_scalars(self, res: FrameResult) -> None:
        r = self.rec
        f = res.filtered_lines
        if res.filtering:
            # per track: sigma of its matched detection (raw lines carry it, rejected ones included)
            raw = res.raw_lines
            for i in range(len(raw)):
                if raw.track_id[i] < 0:
                    continue
                key = f"{LandmarkType(int(raw.type[i])).slug}_{int(raw.track_id[i])}"
                if np.isfinite(raw.sigma[i]):
                    r.log(f"plots/sigma/{key}", rr.Scalars(float(raw.sigma[i])))
                r.log(f"plots/accepted/{key}", rr.Scalars(1.0 if raw.accepted[i] else 0.0))
            for i in range(len(f)):
                if not f.accepted[i] and not np.any(raw.track_id == f.track_id[i]):
                    r.log(f"plots/accepted/{LandmarkType(int(f.type[i])).slug}_{int(f.track_id[i])}", rr.Scalars(0.0))
        gt = res.gt
        if gt is None:
            return
        if self._visibility is None and not self.rule.count_hidden_paint:
            self._visibility = PaintVisibility(self.rig, self.spec)   # built on the first scored frame
        segs = frame_segments(gt, self.spec, self.rule, self._visibility)
        for kind, lines in (("raw", res.raw_lines), ("filtered", f)):
            m = match_frame(lines, segs, self.rule)
            for t, gid, d0, d1 in pair_param_errors(lines, m, self.spec, self.rule):
                key = f"{LandmarkType(t).slug}_{gid}"
                r.log(f"plots/dC0/{kind}/{key}", rr.Scalars(d0))
                r.log(f"plots/dC1/{kind}/{key}", rr.Scalars(d1))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_scalars(path: str | Path, prefix: str = "/plots/") -> dict[str, dict[int, float]]:
    """Read the scalar series back from an .rrd: {entity path: {frame: value}} (tests, tools)."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[int, float]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        ent = str(chunk.entity_path)
        if not ent.startswith(prefix) or chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if "frame" not in names or "Scalars:scalars" not in names:
            continue
        frames = rb.column("frame").to_pylist()
        vals = rb.column("Scalars:scalars").to_pylist()
        d = out.setdefault(ent, {})
        for fr, v in zip(frames, vals, strict=True):
            if v:
                d[int(fr)] = float(v[0])
    return out


def entity_paths(path: str | Path) -> set[str]:
    """All entity paths with data in the recording."""
    from rerun.chunk import RrdReader

    return {str(c.entity_path) for c in RrdReader(str(path)).stream().to_chunks()}

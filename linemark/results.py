"""The pipeline's per-frame result and its JSON form (documented in ``docs/results_format.md``).

``FrameResult`` is what every sink consumes (JSON writer, Rerun logger, studio, metrics). Its JSON
form holds the lines, the vehicle boxes, the pose, the stage timings and the backend's events; the
images and masks stay out of the JSON (they are logged by the Rerun sink or saved as PNGs).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from linemark.errors import LineMarkError
from linemark.fileio import atomic_write_text
from linemark.landmarks import LandmarkType
from linemark.structures import BevMasks, LineDetections, VehicleBoxes

RESULT_FORMAT = "linemark.frame_result"
RESULT_VERSION = 1
STAGES = ("decode", "stitch", "preprocess", "inference", "postprocess", "fitting", "backend", "publish")


@dataclass(frozen=True)
class FrameResult:
    """One processed frame. ``bev`` (H, W, 3) uint8 RGB (None when the frame had no images to stitch);
    ``masks`` at the pipeline's BevSpec; ``vehicles`` in fisheye pixels; ``raw_lines`` = fitting output
    annotated by the backend (sigma, track_id, accepted); ``filtered_lines`` = the backend's published
    tracks (equal to ``raw_lines`` with filtering off); ``stage_ms`` = milliseconds per stage of
    :data:`STAGES`; ``T_world_ego`` (4, 4) or None; ``events`` = backend lifecycle events;
    ``gt`` = the frame's ground truth when known (for sinks that plot errors; not in the JSON);
    ``cars_m`` (K, 2) ego metres = the parked cars the boundary line is drawn through (None without a rig;
    in the JSON as ``parked_cars_m``), ``cars_var_m2`` (K,) m^2 their variances (the key-point noise of the
    cameras that saw them; not in the JSON), ``keypoints_m`` (K, 2) ego metres the same cars' key points before
    the contact-shadow refinement moved them (equal to ``cars_m`` where it moved none; in the JSON as
    ``parked_car_keypoints_m``)."""

    index: int
    timestamp_s: float
    bev: np.ndarray | None
    masks: BevMasks
    vehicles: VehicleBoxes
    raw_lines: LineDetections
    filtered_lines: LineDetections
    stage_ms: dict[str, float]
    T_world_ego: np.ndarray | None = None
    events: tuple[str, ...] = ()
    filtering: bool = True
    gt: Any = field(default=None, repr=False, compare=False)
    cars_m: np.ndarray | None = field(default=None, repr=False, compare=False)
    cars_var_m2: np.ndarray | None = field(default=None, repr=False, compare=False)
    keypoints_m: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def total_ms(self) -> float:
        return float(sum(self.stage_ms.values()))

    def to_json(self) -> dict[str, Any]:
        vb = self.vehicles
        return {
            "format": RESULT_FORMAT, "version": RESULT_VERSION,
            "index": int(self.index), "timestamp_s": float(self.timestamp_s),
            "T_world_ego": None if self.T_world_ego is None else np.asarray(self.T_world_ego).round(6).tolist(),
            "filtering": self.filtering,
            "stage_ms": {k: round(float(self.stage_ms.get(k, 0.0)), 4) for k in STAGES},
            "raw_lines": lines_to_json(self.raw_lines),
            "filtered_lines": lines_to_json(self.filtered_lines),
            "vehicles": [{"camera": int(vb.camera[i]), "box_xyxy": vb.boxes_xyxy[i].round(2).tolist(),
                          "score": round(float(vb.scores[i]), 4),
                          "contact_uv": [_num(v, 2) for v in vb.contact_uv[i]],
                          "contact_spread_px": _num(vb.contact_spread_px[i], 3)} for i in range(len(vb))],
            "parked_cars_m": [] if self.cars_m is None else np.asarray(self.cars_m).round(4).tolist(),
            "parked_car_keypoints_m": [] if self.keypoints_m is None else np.asarray(self.keypoints_m).round(4).tolist(),
            "events": list(self.events),
        }


def _num(x: float, nd: int = 6) -> float | None:
    return None if not math.isfinite(float(x)) else round(float(x), nd)


def lines_to_json(lines: LineDetections) -> list[dict[str, Any]]:
    """LineDetections -> list of JSON objects (NaN -> null)."""
    return [{
        "type": LandmarkType(int(lines.type[i])).slug,
        "slope_px_per_px": _num(lines.slope_px_per_px[i]), "intercept_px": _num(lines.intercept_px[i], 4),
        "lateral_m": _num(lines.lateral_m[i], 5), "heading_rad": _num(lines.heading_rad[i]),
        "center_m": [_num(v, 5) for v in lines.center_m[i]],
        "extent_m": [[_num(v, 5) for v in p] for p in lines.extent_m[i]],
        "score": _num(lines.score[i], 4), "sigma": _num(lines.sigma[i], 4),
        "track_id": int(lines.track_id[i]), "accepted": bool(lines.accepted[i]),
    } for i in range(len(lines))]


def lines_from_json(items: list[dict[str, Any]], source: str = "result") -> LineDetections:
    """Inverse of :func:`lines_to_json` (null -> NaN)."""
    if not items:
        return LineDetections.empty()
    def f(v):
        return np.nan if v is None else float(v)
    try:
        return LineDetections(
            type=[int(LandmarkType[d["type"].upper()]) for d in items],
            slope_px_per_px=[f(d["slope_px_per_px"]) for d in items], intercept_px=[f(d["intercept_px"]) for d in items],
            lateral_m=[f(d["lateral_m"]) for d in items], heading_rad=[f(d["heading_rad"]) for d in items],
            center_m=[[f(v) for v in d["center_m"]] for d in items],
            extent_m=[[[f(v) for v in p] for p in d["extent_m"]] for d in items],
            score=[f(d["score"]) for d in items], sigma=[f(d["sigma"]) for d in items],
            track_id=[int(d["track_id"]) for d in items], accepted=[bool(d["accepted"]) for d in items])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise LineMarkError(f"{source}: field 'lines[]' is malformed ({exc})") from None


def result_path(out_dir: str | Path, index: int) -> Path:
    return Path(out_dir) / "frames" / f"{int(index):06d}.json"


def write_result(out_dir: str | Path, result: FrameResult) -> Path:
    """Write ``frames/<index:06d>.json`` under ``out_dir`` atomically; returns the path."""
    p = result_path(out_dir, result.index)
    atomic_write_text(p, json.dumps(result.to_json(), separators=(",", ":")))
    return p


def read_result(path: str | Path) -> dict[str, Any]:
    """Read one frame result JSON, checking format and version; lines become LineDetections."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise LineMarkError(f"{p}: cannot read frame result ({exc})") from None
    if d.get("format") != RESULT_FORMAT or d.get("version") != RESULT_VERSION:
        raise LineMarkError(f"{p}: field 'format'/'version' is {d.get('format')!r}/{d.get('version')!r}, "
                            f"expected '{RESULT_FORMAT}'/{RESULT_VERSION}")
    d["raw_lines"] = lines_from_json(d["raw_lines"], str(p))
    d["filtered_lines"] = lines_from_json(d["filtered_lines"], str(p))
    return d

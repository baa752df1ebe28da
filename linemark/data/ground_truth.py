"""Per-frame ground truth: landmark polylines, the BEV class mask and vehicle boxes (2D and 3D).

Everything is in the ego frame of that frame (x forward, y left, z up, metres), except the 2D boxes
(XYXY pixels of the fisheye image at the sequence's image size) and the mask (pixels of the
sequence's :class:`~linemark.geometry.bev.BevSpec`). JSON form: see ``docs/sequence_format.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from linemark.errors import SequenceError
from linemark.landmarks import LandmarkType
from linemark.structures import VehicleBoxes

GT_FORMAT = "linemark.frame_gt"
GT_VERSION = 1
COLOURS = ("white", "yellow")


@dataclass(frozen=True)
class GtLine:
    """One landmark instance: a polyline ``points_m`` (K, 2) in ego metres (x, y).

    ``instance_id`` is stable across the frames of a sequence. ``dashed`` lines keep one polyline
    over all their dashes (the mask holds only the painted dashes). ``width_m`` is the paint width
    (0 for the virtual vehicle-boundary line). ``role`` refines the type: for parking lines
    ``"longitudinal"`` (fitted, along the slot entrances / slot ends) or ``"divider"`` (the slot
    separators, labelled but not fitted); ``"boundary"`` for the vehicle boundary line.
    """

    instance_id: int
    type: LandmarkType
    points_m: np.ndarray
    dashed: bool = False
    colour: str = "white"
    width_m: float = 0.15
    role: str = ""

    def __post_init__(self) -> None:
        pts = np.asarray(self.points_m, dtype=np.float64).reshape(-1, 2)
        object.__setattr__(self, "points_m", pts)
        object.__setattr__(self, "type", LandmarkType(int(self.type)))
        object.__setattr__(self, "instance_id", int(self.instance_id))

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.instance_id, "type": self.type.slug, "points_m": np.round(self.points_m, 5).tolist(),
                "dashed": self.dashed, "colour": self.colour, "width_m": round(float(self.width_m), 5),
                "role": self.role}

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str) -> GtLine:
        try:
            t = LandmarkType[str(d["type"]).upper()]
        except KeyError:
            raise SequenceError(f"{source}: field 'lines[].type' is {d.get('type')!r}, expected one of "
                                f"{[t.slug for t in LandmarkType]}") from None
        pts = np.asarray(d.get("points_m", []), dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.all(np.isfinite(pts)):
            raise SequenceError(f"{source}: field 'lines[{d.get('id')}].points_m' must be a finite (K>=2, 2) list")
        colour = str(d.get("colour", "white"))
        if colour not in COLOURS:
            raise SequenceError(f"{source}: field 'lines[{d.get('id')}].colour' is {colour!r}, expected {COLOURS}")
        return cls(int(d["id"]), t, pts, bool(d.get("dashed", False)), colour, float(d.get("width_m", 0.15)),
                   str(d.get("role", "")))


@dataclass(frozen=True)
class GtVehicle:
    """A vehicle's 3D box in the ego frame: ``center_m`` (3,) (box centre, z = h/2 on flat ground),
    ``size_m`` (3,) = (length, width, height), ``yaw_rad`` about ego z (0 = along ego x)."""

    track_id: int
    center_m: np.ndarray
    size_m: np.ndarray
    yaw_rad: float
    parked: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", np.asarray(self.center_m, dtype=np.float64).reshape(3))
        object.__setattr__(self, "size_m", np.asarray(self.size_m, dtype=np.float64).reshape(3))
        object.__setattr__(self, "track_id", int(self.track_id))
        object.__setattr__(self, "yaw_rad", float(self.yaw_rad))

    def footprint_m(self) -> np.ndarray:
        """(4, 2) ground corners (x, y) in ego metres: front-left, front-right, rear-right, rear-left."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        l2, w2 = self.size_m[0] / 2, self.size_m[1] / 2
        local = np.array([[l2, w2], [l2, -w2], [-l2, -w2], [-l2, w2]])
        return local @ np.array([[c, s], [-s, c]]) + self.center_m[:2]

    def to_dict(self) -> dict[str, Any]:
        return {"track_id": self.track_id, "center_m": np.round(self.center_m, 5).tolist(),
                "size_m": np.round(self.size_m, 5).tolist(), "yaw_rad": round(self.yaw_rad, 6), "parked": self.parked}

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str) -> GtVehicle:
        try:
            return cls(int(d["track_id"]), d["center_m"], d["size_m"], float(d["yaw_rad"]), bool(d.get("parked", True)))
        except (KeyError, TypeError, ValueError) as exc:
            raise SequenceError(f"{source}: field 'vehicles_3d[]' is malformed ({exc})") from None


@dataclass(frozen=True)
class FrameGroundTruth:
    """Ground truth of one frame.

    ``lines``: painted landmarks (parking/lane/median) and the virtual vehicle-boundary lines;
    ``bev_mask``: (H, W) uint8 :class:`~linemark.landmarks.MaskClass` ids at the sequence's BevSpec;
    ``vehicles_2d``: per-camera boxes (scores 1, track ids, parked) with ``occlusion`` (N,) float32 in
    [0, 1] (fraction of the vehicle's unoccluded silhouette hidden by other objects or the ego body);
    ``vehicles_3d``: every vehicle near the ego (within the rendered range) as a 3D box in ego.
    The boxes of ``vehicles_2d`` are *amodal* (the whole vehicle as projected, clipped to the image);
    ``visible_xyxy`` (N, 4) float32 is the box of its pixels actually visible (NaN if unknown).
    """

    lines: list[GtLine]
    bev_mask: np.ndarray
    vehicles_2d: VehicleBoxes = field(default_factory=VehicleBoxes.empty)
    occlusion: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    vehicles_3d: list[GtVehicle] = field(default_factory=list)
    visible_xyxy: np.ndarray | None = None

    def __post_init__(self) -> None:
        m = np.asarray(self.bev_mask)
        if m.ndim != 2:
            raise ValueError(f"FrameGroundTruth: bev_mask must be (H, W), got {m.shape}")
        object.__setattr__(self, "bev_mask", m.astype(np.uint8, copy=False))
        occ = np.asarray(self.occlusion, dtype=np.float32).reshape(-1)
        if len(occ) != len(self.vehicles_2d):
            raise ValueError(f"FrameGroundTruth: occlusion has {len(occ)} values for {len(self.vehicles_2d)} boxes")
        object.__setattr__(self, "occlusion", occ)
        vis = (np.full((len(occ), 4), np.nan, np.float32) if self.visible_xyxy is None
               else np.asarray(self.visible_xyxy, np.float32).reshape(-1, 4))
        if len(vis) != len(occ):
            raise ValueError(f"FrameGroundTruth: visible_xyxy has {len(vis)} rows for {len(occ)} boxes")
        object.__setattr__(self, "visible_xyxy", vis)

    def lines_of_type(self, t: LandmarkType) -> list[GtLine]:
        return [ln for ln in self.lines if ln.type == t]

    # ------------------------------------------------------------------ JSON (mask stored apart)
    def to_dict(self) -> dict[str, Any]:
        vb = self.vehicles_2d
        return {
            "format": GT_FORMAT, "version": GT_VERSION,
            "lines": [ln.to_dict() for ln in self.lines],
            "vehicles_2d": [
                {"camera": int(vb.camera[i]), "box_xyxy": np.round(vb.boxes_xyxy[i].astype(float), 3).tolist(),
                 "track_id": int(vb.track_id[i]), "parked": bool(vb.parked[i]),
                 "occlusion": round(float(self.occlusion[i]), 4),
                 "contact_uv": (None if np.isnan(vb.contact_uv[i]).any()
                                else np.round(vb.contact_uv[i].astype(float), 3).tolist()),
                 "visible_xyxy": (None if np.isnan(self.visible_xyxy[i]).any()
                                  else np.round(self.visible_xyxy[i].astype(float), 3).tolist())}
                for i in range(len(vb))
            ],
            "vehicles_3d": [v.to_dict() for v in self.vehicles_3d],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], bev_mask: np.ndarray, source: str) -> FrameGroundTruth:
        if not isinstance(d, dict) or d.get("format") != GT_FORMAT:
            raise SequenceError(f"{source}: field 'format' must be '{GT_FORMAT}'")
        if d.get("version") != GT_VERSION:
            raise SequenceError(f"{source}: field 'version' is {d.get('version')!r}, this LineMark reads {GT_VERSION}")
        lines = [GtLine.from_dict(x, source) for x in d.get("lines", [])]
        v2 = d.get("vehicles_2d", [])
        try:
            boxes = np.array([x["box_xyxy"] for x in v2], np.float32).reshape(-1, 4)
            cams = np.array([x["camera"] for x in v2], np.int8)
            vb = VehicleBoxes(boxes, np.ones(len(v2), np.float32), cams,
                              np.array([x["track_id"] for x in v2], np.int32),
                              np.array([x.get("parked", True) for x in v2], bool),
                              np.array([x.get("contact_uv") or [np.nan] * 2 for x in v2], np.float32).reshape(-1, 2))
            occ = np.array([x.get("occlusion", 0.0) for x in v2], np.float32)
            vis = np.array([x.get("visible_xyxy") or [np.nan] * 4 for x in v2], np.float32).reshape(-1, 4)
        except (KeyError, TypeError, ValueError) as exc:
            raise SequenceError(f"{source}: field 'vehicles_2d[]' is malformed ({exc})") from None
        if len(cams) and (cams.min() < 0 or cams.max() > 3):
            raise SequenceError(f"{source}: field 'vehicles_2d[].camera' must be 0..3 (CAMERA_ORDER index)")
        v3 = [GtVehicle.from_dict(x, source) for x in d.get("vehicles_3d", [])]
        return cls(lines, bev_mask, vb, occ, v3, vis)

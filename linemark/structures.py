"""Typed containers passed between pipeline stages (detectron2-style: one array per field, one length).

Conventions:
  * boxes are XYXY in image pixels (float32), per fisheye camera;
  * BEV masks are (H, W) uint8 class ids of :class:`~linemark.landmarks.MaskClass`;
  * lines are straight segments in ego metres (x forward, y left) with their BEV-pixel fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from linemark.geometry.rig import CAMERA_ORDER, CameraName
from linemark.landmarks import LandmarkType


@dataclass(frozen=True)
class BevMasks:
    """Segmentation output at BEV resolution.

    ``probs``: (C, H, W) float32 softmax probabilities (C = 4 mask classes);
    ``labels``: (H, W) uint8 argmax class ids.
    """

    probs: np.ndarray
    labels: np.ndarray

    def __post_init__(self) -> None:
        if self.labels.ndim != 2 or self.probs.ndim != 3 or self.probs.shape[1:] != self.labels.shape:
            raise ValueError(f"BevMasks: probs {self.probs.shape} and labels {self.labels.shape} disagree")

    @classmethod
    def from_labels(cls, labels: np.ndarray, num_classes: int = 4) -> BevMasks:
        """One-hot probabilities from a hard label mask (ground truth as a 'perfect network')."""
        labels = np.asarray(labels, dtype=np.uint8)
        probs = (labels[None] == np.arange(num_classes, dtype=np.uint8)[:, None, None]).astype(np.float32)
        return cls(probs=probs, labels=labels)

    def class_mask(self, cls_id: int) -> np.ndarray:
        """(H, W) bool mask of one class."""
        return self.labels == cls_id


@dataclass(frozen=True)
class VehicleBoxes:
    """Vehicle detections (or ground truth) on the fisheye views, all fields of length N.

    ``boxes_xyxy``: (N, 4) float32 pixels; ``scores``: (N,) float32 in [0, 1] (1 for ground truth);
    ``camera``: (N,) int8 index into :data:`~linemark.geometry.rig.CAMERA_ORDER`;
    ``track_id``: (N,) int32 (-1 if unknown); ``parked``: (N,) bool (True if known parked);
    ``contact_uv``: (N, 2) float32 pixels of the car's *ground contact key point* (the middle of its
    footprint edge facing the ego, on the ground, projected into this view; it may lie outside the box
    or the image), NaN where unknown. Ground truth carries it; LineMarkNet regresses it (CenterNet
    keypoint offset); the boundary-line fit places it on the ground with the IPM.
    ``contact_spread_px``: (N,) float32 how uncertain that key point is, camera pixels: the spread (root of the
    summed u and v variances) of the contact refiner's soft-argmax distribution over its grid, where the refiner
    re-read the key point (``linemark.net.keypoint_refiner``); NaN where unknown (ground truth, the network's own).
    """

    boxes_xyxy: np.ndarray
    scores: np.ndarray
    camera: np.ndarray
    track_id: np.ndarray = field(default=None)  # type: ignore[assignment]
    parked: np.ndarray = field(default=None)  # type: ignore[assignment]
    contact_uv: np.ndarray = field(default=None)  # type: ignore[assignment]
    contact_spread_px: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        b = np.asarray(self.boxes_xyxy, dtype=np.float32).reshape(-1, 4)
        n = len(b)
        object.__setattr__(self, "boxes_xyxy", b)
        object.__setattr__(self, "scores", np.asarray(self.scores, dtype=np.float32).reshape(n))
        object.__setattr__(self, "camera", np.asarray(self.camera, dtype=np.int8).reshape(n))
        tid = np.full(n, -1, np.int32) if self.track_id is None else np.asarray(self.track_id, np.int32).reshape(n)
        object.__setattr__(self, "track_id", tid)
        pk = np.ones(n, bool) if self.parked is None else np.asarray(self.parked, bool).reshape(n)
        object.__setattr__(self, "parked", pk)
        kp = (np.full((n, 2), np.nan, np.float32) if self.contact_uv is None
              else np.asarray(self.contact_uv, np.float32).reshape(n, 2))
        object.__setattr__(self, "contact_uv", kp)
        sp = (np.full(n, np.nan, np.float32) if self.contact_spread_px is None
              else np.asarray(self.contact_spread_px, np.float32).reshape(n))
        object.__setattr__(self, "contact_spread_px", sp)

    def __len__(self) -> int:
        return len(self.boxes_xyxy)

    @classmethod
    def empty(cls) -> VehicleBoxes:
        return cls(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int8))

    def __getitem__(self, idx) -> VehicleBoxes:
        return VehicleBoxes(self.boxes_xyxy[idx], self.scores[idx], self.camera[idx], self.track_id[idx], self.parked[idx],
                            self.contact_uv[idx], self.contact_spread_px[idx])

    def for_camera(self, cam: CameraName | str) -> VehicleBoxes:
        return self[self.camera == CAMERA_ORDER.index(CameraName(cam))]

    @staticmethod
    def concat(parts: list[VehicleBoxes]) -> VehicleBoxes:
        if not parts:
            return VehicleBoxes.empty()
        return VehicleBoxes(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(VehicleBoxes)))


@dataclass(frozen=True)
class LineDetections:
    """Straight line landmarks of one frame, all fields of length N.

    BEV-pixel fit (see ``docs/fitting.md``): the column is a function of the row,
    ``u = slope_px_per_px * (v - ref_row_px) + intercept_px`` with ``ref_row_px`` the ego row of the BEV
    (so the intercept is the line's column level with the ego origin).

    Ego metres: ``lateral_m`` = signed y of the line where it crosses x = 0 (left positive),
    ``heading_rad`` = angle of the line against the ego x axis (positive turning left), in (-pi/2, pi/2].
    ``center_m``: (N, 2) centre of the visible extent (x, y); ``extent_m``: (N, 2, 2) segment endpoints.
    ``sigma``: (N,) inconsistency score (NaN if not filtered); ``track_id``: (N,) int32 (-1 raw);
    ``accepted``: (N,) bool (the backend's verdict; True for raw lines).
    """

    type: np.ndarray
    slope_px_per_px: np.ndarray
    intercept_px: np.ndarray
    lateral_m: np.ndarray
    heading_rad: np.ndarray
    center_m: np.ndarray
    extent_m: np.ndarray
    score: np.ndarray = field(default=None)  # type: ignore[assignment]
    sigma: np.ndarray = field(default=None)  # type: ignore[assignment]
    track_id: np.ndarray = field(default=None)  # type: ignore[assignment]
    accepted: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        t = np.asarray(self.type, dtype=np.int8).reshape(-1)
        n = len(t)
        object.__setattr__(self, "type", t)
        for name in ("slope_px_per_px", "intercept_px", "lateral_m", "heading_rad"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), np.float64).reshape(n))
        object.__setattr__(self, "center_m", np.asarray(self.center_m, np.float64).reshape(n, 2))
        object.__setattr__(self, "extent_m", np.asarray(self.extent_m, np.float64).reshape(n, 2, 2))
        for name, v in _optional_fields(n, {name: getattr(self, name) for name in _OPTIONAL}).items():
            object.__setattr__(self, name, v)

    def __len__(self) -> int:
        return len(self.type)

    def __getitem__(self, idx) -> LineDetections:
        return LineDetections(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def of_type(self, t: LandmarkType) -> LineDetections:
        return self[self.type == int(t)]

    @classmethod
    def empty(cls) -> LineDetections:
        z = np.zeros(0)
        return cls(np.zeros(0, np.int8), z, z, z, z, np.zeros((0, 2)), np.zeros((0, 2, 2)))

    @classmethod
    def from_arrays(cls, type: np.ndarray, slope_px_per_px: np.ndarray, intercept_px: np.ndarray,
                    lateral_m: np.ndarray, heading_rad: np.ndarray, center_m: np.ndarray, extent_m: np.ndarray,
                    **optional) -> LineDetections:
        """A :class:`LineDetections` of fields that have their dtypes and shapes already (``type`` (N,)
        int8, the float fields float64 (N,), ``center_m`` (N, 2), ``extent_m`` (N, 2, 2)), without
        validating them; ``optional``: ``score`` / ``sigma`` / ``track_id`` / ``accepted`` (anything
        array-like of length N, converted as the constructor does; missing ones take its defaults). For
        the producers that build the arrays themselves (a frame has a handful of lines: the constructor's
        two dozen numpy calls were a noticeable part of it)."""
        out = object.__new__(cls)
        out.__dict__.update(type=type, slope_px_per_px=slope_px_per_px, intercept_px=intercept_px, lateral_m=lateral_m,
                            heading_rad=heading_rad, center_m=center_m, extent_m=extent_m)
        out.__dict__.update(_optional_fields(len(type), {name: optional.pop(name, None) for name in _OPTIONAL}))
        if optional:
            raise TypeError(f"LineDetections.from_arrays: unknown fields {sorted(optional)}")
        return out

    @staticmethod
    def concat(parts: list[LineDetections]) -> LineDetections:
        parts = [p for p in parts if len(p)]
        if not parts:
            return LineDetections.empty()
        # the parts' fields have their dtypes and shapes already, and so have the concatenations: no
        # validation (a noticeable part of the backend's step on a handful of lines)
        out = object.__new__(LineDetections)
        out.__dict__.update({name: np.concatenate([getattr(p, name) for p in parts]) for name in _LINE_FIELDS})
        return out


_LINE_FIELDS = tuple(f.name for f in fields(LineDetections))

# the optional fields of LineDetections: (dtype, default value)
_OPTIONAL = {"score": (np.float64, 1.0), "sigma": (np.float64, np.nan), "track_id": (np.int32, -1), "accepted": (bool, True)}


def _optional_fields(n: int, given: dict[str, object]) -> dict[str, np.ndarray]:
    """The optional :class:`LineDetections` fields of N lines: each given value as an (N,) array of its
    dtype, None -> the field's default."""
    return {name: np.full(n, val, dt) if given[name] is None else np.asarray(given[name], dt).reshape(n)
            for name, (dt, val) in _OPTIONAL.items()}

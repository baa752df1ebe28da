"""The surround-view rig: four named cameras, each a camera model, an image size and a pose in ego.

Stored as one versioned JSON file, ``rig.json`` (see ``docs/rig.md``)::

    {"format": "linemark.rig", "version": 1, "name": "...",
     "cameras": {"front": {"model": {...camera_from_dict...}, "T_ego_cam": [[4x4]]}, ...},
     "source": {...free-form provenance...}}

Ego frame: x forward, y left, z up, metres; origin on the ground below the centre of the car's
footprint rectangle (see ``docs/frames.md``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from linemark.errors import CalibrationError
from linemark.fileio import atomic_write_text
from linemark.geometry.camera import CameraModel, camera_from_dict
from linemark.geometry.transforms import apply_T, inv_T

RIG_FORMAT = "linemark.rig"
RIG_VERSION = 1


class CameraName(StrEnum):
    FRONT = "front"
    REAR = "rear"
    LEFT = "left"
    RIGHT = "right"


CAMERA_ORDER: tuple[CameraName, ...] = (CameraName.FRONT, CameraName.REAR, CameraName.LEFT, CameraName.RIGHT)


@dataclass(frozen=True)
class EgoFootprint:
    """The ego car's footprint on the ground, metres, in the ego frame (origin = footprint centre)."""

    length_m: float = 4.7
    width_m: float = 1.9

    def contains(self, points_in_ego_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        p = np.asarray(points_in_ego_m)
        return (np.abs(p[..., 0]) <= self.length_m / 2 + margin_m) & (np.abs(p[..., 1]) <= self.width_m / 2 + margin_m)


@dataclass(frozen=True)
class RigCamera:
    """One camera of the rig. ``T_ego_cam`` (4, 4) maps camera-frame points into the ego frame."""

    name: CameraName
    model: CameraModel
    T_ego_cam: np.ndarray

    def __post_init__(self) -> None:
        T = np.asarray(self.T_ego_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise CalibrationError(f"camera '{self.name}': field 'T_ego_cam' must be 4x4, got shape {T.shape}")
        if not np.all(np.isfinite(T)):
            raise CalibrationError(f"camera '{self.name}': field 'T_ego_cam' contains NaN or inf")
        R = T[:3, :3]
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-5 or abs(np.linalg.det(R) - 1) > 1e-5:
            raise CalibrationError(f"camera '{self.name}': field 'T_ego_cam' rotation is not orthonormal")
        object.__setattr__(self, "T_ego_cam", T)

    @property
    def T_cam_ego(self) -> np.ndarray:
        return inv_T(self.T_ego_cam)

    @property
    def image_size(self) -> tuple[int, int]:
        return self.model.image_size

    def project_ego(self, points_in_ego: np.ndarray) -> np.ndarray:
        """(N, 3) ego points -> (N, 2) pixels of this camera (NaN outside its FOV)."""
        return self.model.project(apply_T(self.T_cam_ego, points_in_ego))

    def rays_in_ego(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixels -> (origin (3,), unit directions (N, 3)) in the ego frame."""
        rays_cam = self.model.unproject(pixels)
        return self.T_ego_cam[:3, 3].copy(), rays_cam @ self.T_ego_cam[:3, :3].T


@dataclass(frozen=True)
class Rig:
    """Four cameras keyed by :class:`CameraName`, plus the ego footprint."""

    cameras: dict[CameraName, RigCamera]
    name: str = "rig"
    footprint: EgoFootprint = field(default_factory=EgoFootprint)
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [c.value for c in CAMERA_ORDER if c not in self.cameras]
        if missing:
            raise CalibrationError(f"rig '{self.name}': missing camera(s) {', '.join(missing)}")

    def __getitem__(self, name: CameraName | str) -> RigCamera:
        return self.cameras[CameraName(name)]

    def __iter__(self):
        return (self.cameras[c] for c in CAMERA_ORDER)

    def scaled(self, image_size: tuple[int, int]) -> Rig:
        """The same rig with every camera rescaled to ``image_size`` (width, height)."""
        cams = {n: RigCamera(n, c.model.scaled(image_size), c.T_ego_cam) for n, c in self.cameras.items()}
        return Rig(cams, name=self.name, footprint=self.footprint, source=self.source)

    # ---------------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": RIG_FORMAT,
            "version": RIG_VERSION,
            "name": self.name,
            "footprint": {"length_m": self.footprint.length_m, "width_m": self.footprint.width_m},
            "cameras": {
                c.name.value: {"model": c.model.to_dict(), "T_ego_cam": c.T_ego_cam.tolist()} for c in self
            },
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "rig.json") -> Rig:
        if not isinstance(d, dict) or d.get("format") != RIG_FORMAT:
            raise CalibrationError(f"{source}: field 'format' must be '{RIG_FORMAT}'")
        if d.get("version") != RIG_VERSION:
            raise CalibrationError(f"{source}: field 'version' is {d.get('version')!r}, this LineMark reads {RIG_VERSION}")
        cams_d = d.get("cameras")
        if not isinstance(cams_d, dict):
            raise CalibrationError(f"{source}: field 'cameras' must be an object keyed by camera name")
        cams: dict[CameraName, RigCamera] = {}
        for key, cd in cams_d.items():
            try:
                name = CameraName(key)
            except ValueError:
                raise CalibrationError(f"{source}: field 'cameras.{key}' is not one of front/rear/left/right") from None
            if "model" not in cd or "T_ego_cam" not in cd:
                raise CalibrationError(f"{source}: camera '{key}': missing field 'model' or 'T_ego_cam'")
            model = camera_from_dict(cd["model"], name=key, source=source)
            try:
                T = np.asarray(cd["T_ego_cam"], dtype=np.float64)
            except (TypeError, ValueError):
                raise CalibrationError(f"{source}: camera '{key}': field 'T_ego_cam' is not a numeric 4x4 matrix") from None
            try:
                cams[name] = RigCamera(name, model, T)
            except CalibrationError as exc:
                raise CalibrationError(f"{source}: {exc}") from None
        fp = d.get("footprint", {})
        try:
            return cls(cams, name=str(d.get("name", "rig")), footprint=EgoFootprint(**fp), source=d.get("source", {}))
        except CalibrationError as exc:
            raise CalibrationError(f"{source}: {exc}") from None

    def save(self, path: str | os.PathLike) -> None:
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | os.PathLike) -> Rig:
        p = Path(path)
        try:
            d = json.loads(p.read_text())
        except FileNotFoundError:
            raise CalibrationError(f"{p}: file not found") from None
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        return cls.from_dict(d, source=str(p))

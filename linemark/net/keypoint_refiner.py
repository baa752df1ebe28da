"""The contact key-point refiner at run time (torch-free): LineMarkNet's key points re-read in the camera's pixels.

LineMarkNet regresses each parked car's ground-contact key point (``VehicleBoxes.contact_uv``) from views it reads
at 256x192: about 9 camera pixels off at the median, 0.1-0.3 m on the ground, where the boundary line needs
about 0.1 m (``docs/evaluation.md``, session 30). The refiner (:mod:`linemark.net.model.refiner`, trained by
``python -m linemark.net.train_refiner``) takes a ``CROP_PX`` square of the full-resolution view centred on each
such key point and returns the key point inside it:

1. **which boxes:** the parked boxes with a finite key point and a score of at least ``min_score`` whose key
   point, placed on the ground by the rig's tabulated IPM (:func:`~linemark.fitting.boundary.keypoints_to_ground`),
   lies beside the ego within reach of the boundary line (:class:`RefineSelection`). The others keep theirs.
2. **the crops:** (N, S, S, 3) uint8, the view's pixels ``floor(uv) - S/2 ..`` (zeros outside the image), all
   boxes of a frame in one onnxruntime call;
3. **the key point:** the crop's origin plus the graph's (N, 2) output (crop pixels, pixel centres at k + 0.5);
   with a graph that has the second output ``spread`` (:mod:`linemark.net.refiner_spread`), each refined box's
   ``VehicleBoxes.contact_spread_px`` (the soft-argmax's spread: how uncertain the key point is).

The refined key points have other errors than the network's, so the pipeline's key-point calibrations (the ground
noise per camera, the bias share, the angled-row shift: ``linemark.pipeline.resolve_config``) are measured for the
network *with* this refiner and kept in the refiner's sidecar (``<refiner>.json``, fields ``keypoints`` and
``contact``, each with the network's ``network_sha256``); ``python -m linemark.eval.keypoints`` and
``python -m linemark.eval.contact`` with ``--write-sidecar`` write them there when a refiner is in use.

Sidecar (``<refiner>.json``)::

    {"format": "linemark.refiner", "version": 1, "crop_px": 96, "inputs": {"crops": ["n", 3, 96, 96]},
     "outputs": {"uv": ["n", 2], "spread": ["n"]}, "onnx_sha256": "...", "training": {"command": "...", "options": {...},
     "metrics": {...}}, "keypoints": {...}, "contact": {...}}
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from linemark.errors import ModelError
from linemark.fileio import atomic_write_text
from linemark.net.refiner_spread import SPREAD_OUTPUT
from linemark.net.runtime import MODELS_DIR, open_session
from linemark.net.sidecar import sidecar_path
from linemark.structures import VehicleBoxes

REFINER_FORMAT = "linemark.refiner"
REFINER_VERSION = 1
SHIPPED_REFINER = MODELS_DIR / "refiner.onnx"


@dataclass(frozen=True)
class RefineSelection:
    """Which boxes are refined (step 1 of the module doc): parked, a finite key point, ``score >= min_score`` (the
    fitting's ``boundary_min_score``: the boxes below it give no key point), and on the ground between
    ``min_lateral_m`` and ``max_lateral_m`` to the side (|y|) and within ``max_along_m`` (|x|) of the ego's centre
    (metres): the cars the boundary rule can pick in the 600x480 BEV at 3 cm (7.2 m to each side plus the contact
    search's 0.6 m; 9 m along plus the line's 0.9 m pad), not those in the ego's path."""

    min_score: float = 0.5
    min_lateral_m: float = 0.5
    max_lateral_m: float = 8.0
    max_along_m: float = 10.0


def crops_at(views: list[np.ndarray], uv: np.ndarray, camera: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, size, size, 3) uint8 crops of ``views`` (four (H, W, 3) uint8, CAMERA_ORDER) centred on the pixels ``uv``
    (N, 2) of cameras ``camera`` (N,): crop k holds the view's pixels from ``origin[k] = floor(uv[k]) - size // 2``
    (zeros outside the image); returns (crops, (N, 2) int64 origins (u, v))."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    cam = np.asarray(camera, np.int64).reshape(-1)
    n = len(uv)
    out = np.zeros((n, size, size, 3), np.uint8)
    origin = np.floor(uv).astype(np.int64) - size // 2
    for k in range(n):
        img = views[int(cam[k])]
        h, w = img.shape[:2]
        u0, v0 = int(origin[k, 0]), int(origin[k, 1])
        a0, b0, a1, b1 = max(u0, 0), max(v0, 0), min(u0 + size, w), min(v0 + size, h)
        if a1 > a0 and b1 > b0:
            out[k, b0 - v0:b1 - v0, a0 - u0:a1 - u0] = img[b0:b1, a0:a1]
    return out, origin


def read_refiner_sidecar(onnx_path: str | os.PathLike) -> dict[str, Any]:
    """The refiner's sidecar; :class:`ModelError` naming the file and field when unusable."""
    from linemark.net.sidecar import read_json_sidecar

    p = sidecar_path(onnx_path)
    d = read_json_sidecar(onnx_path, REFINER_FORMAT, REFINER_VERSION,
                          "refiner sidecar not found (train_refiner writes it next to the .onnx)")
    c = d.get("crop_px")
    if not (isinstance(c, int) and not isinstance(c, bool) and 16 <= c <= 512 and c % 4 == 0):
        raise ModelError(f"{p}: field 'crop_px' must be an integer in [16, 512] divisible by 4, got {c!r}")
    return d


def write_refiner_sidecar(onnx_path: str | os.PathLike, crop_px: int, training: dict[str, Any]) -> Path:
    from linemark.net.sidecar import file_sha256

    d = {"format": REFINER_FORMAT, "version": REFINER_VERSION, "crop_px": int(crop_px),
         "inputs": {"crops": ["n", 3, int(crop_px), int(crop_px)]}, "outputs": {"uv": ["n", 2], SPREAD_OUTPUT: ["n"]},
         "onnx_sha256": file_sha256(onnx_path), "training": training}
    p = sidecar_path(onnx_path)
    atomic_write_text(p, json.dumps(d, indent=1))
    return p


class KeypointRefiner:
    """An onnxruntime session of an exported :class:`~linemark.net.model.refiner.ContactRefiner` plus its sidecar;
    use :meth:`load`. ``keypoint_std_m``, ``keypoint_bias_share``, ``contact_angled_outward_m`` and
    ``contact_refined_outward_m``: the key-point calibrations measured with this refiner (None where not measured); ``keypoint_spread_std`` the table that
    turns a key point's spread into its ground noise (None where not measured, or without the ``spread`` output);
    ``has_spread``: whether the graph gives the spread."""

    def __init__(self, session, sidecar: dict, path: Path, selection: RefineSelection | None = None) -> None:
        from linemark.net.sidecar import (
            contact_angled_outward,
            contact_refined_outward,
            keypoint_bias_share,
            keypoint_spread_std,
            keypoint_std,
        )

        self._session = session
        self.sidecar = sidecar
        self.path = Path(path)
        self.crop_px = int(sidecar["crop_px"])
        self.selection = selection or RefineSelection()
        where = str(sidecar_path(path))
        self.keypoint_std_m = keypoint_std(sidecar.get("keypoints"), where)
        self.keypoint_bias_share = keypoint_bias_share(sidecar.get("keypoints"), where)
        self.contact_angled_outward_m = contact_angled_outward(sidecar.get("contact"), where)
        self.contact_refined_outward_m = contact_refined_outward(sidecar.get("contact"), where)
        self.has_spread = SPREAD_OUTPUT in [o.name for o in session.get_outputs()]
        spread = keypoint_spread_std(sidecar.get("keypoints"), where)
        if spread is not None and not self.has_spread:
            raise ModelError(f"{where}: field 'keypoints.spread_std' needs the graph's output {SPREAD_OUTPUT!r}, "
                             f"which {self.path} lacks (python -m linemark.net.refiner_spread adds it)")
        self.keypoint_spread_std = spread

    @classmethod
    def load(cls, path: str | os.PathLike | None = None, threads: int = 2,
             selection: RefineSelection | None = None) -> KeypointRefiner:
        """Open a refiner (None: the shipped one); :class:`ModelError` on a missing or corrupt file."""
        p = Path(path) if path is not None else SHIPPED_REFINER
        if not p.is_file():
            raise ModelError(f"{p}: refiner file not found")
        side = read_refiner_sidecar(p)
        sess = open_session(p, threads)
        shape = list(sess.get_inputs()[0].shape)
        if shape[1:] != [3, side["crop_px"], side["crop_px"]]:
            raise ModelError(f"{p}: input has shape {shape}, the sidecar field 'crop_px' says {side['crop_px']}")
        return cls(sess, side, p, selection)

    def refine_uv(self, views: list[np.ndarray], uv: np.ndarray, camera: np.ndarray) -> np.ndarray:
        """(N, 2) key points ``uv`` of cameras ``camera`` (N,) in ``views`` -> (N, 2) float64 refined key points."""
        return self.refine_uv_spread(views, uv, camera)[0]

    def refine_uv_spread(self, views: list[np.ndarray], uv: np.ndarray, camera: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`refine_uv` and (N,) float64 each key point's spread, camera pixels (NaN without the graph's
        ``spread`` output)."""
        uv = np.asarray(uv, np.float64).reshape(-1, 2)
        if len(uv) == 0:
            return uv.copy(), np.zeros(0)
        crops, origin = crops_at(views, uv, camera, self.crop_px)
        x = np.ascontiguousarray(crops.transpose(0, 3, 1, 2), np.float32)
        names = ["uv", SPREAD_OUTPUT] if self.has_spread else ["uv"]     # (by name: not the graph's output order)
        out = self._session.run(names, {"crops": x})
        spread = np.asarray(out[1], np.float64).reshape(len(uv)) if self.has_spread else np.full(len(uv), np.nan)
        return origin + np.asarray(out[0], np.float64), spread

    def select(self, vehicles: VehicleBoxes, rig) -> np.ndarray:
        """(N,) bool: the boxes of ``vehicles`` that :meth:`refine` moves (step 1 of the module doc); without a
        ``rig`` (None) every parked box with a key point and the score, wherever it lies."""
        from linemark.fitting.boundary import keypoints_to_ground

        s = self.selection
        ok = vehicles.parked & (vehicles.scores >= s.min_score) & np.isfinite(vehicles.contact_uv).all(axis=1)
        ok &= (vehicles.camera >= 0) & (vehicles.camera < 4)
        idx = ok.nonzero()[0]
        if len(idx) and rig is not None:
            g = keypoints_to_ground(rig, vehicles.contact_uv[idx], vehicles.camera[idx])
            with np.errstate(invalid="ignore"):
                ay = np.abs(g[:, 1])
                near = (ay >= s.min_lateral_m) & (ay <= s.max_lateral_m) & (np.abs(g[:, 0]) <= s.max_along_m)
            ok[idx[~near]] = False
        return ok

    def refine(self, views: list[np.ndarray], vehicles: VehicleBoxes, rig) -> tuple[VehicleBoxes, float]:
        """``vehicles`` with the key points of the selected boxes (:meth:`select`) refined in ``views`` (four
        (H, W, 3) uint8, CAMERA_ORDER, the full-resolution views); returns (vehicles, ms spent)."""
        t0 = time.perf_counter()
        sel = self.select(vehicles, rig)
        if not sel.any():
            return vehicles, (time.perf_counter() - t0) * 1e3
        uv = vehicles.contact_uv.astype(np.float64)
        spread = vehicles.contact_spread_px.copy()
        uv[sel], spread[sel] = self.refine_uv_spread(views, uv[sel], vehicles.camera[sel])
        out = VehicleBoxes(vehicles.boxes_xyxy, vehicles.scores, vehicles.camera, vehicles.track_id, vehicles.parked,
                           uv.astype(np.float32), spread)
        return out, (time.perf_counter() - t0) * 1e3


def write_refiner_calibration(onnx_path: str | os.PathLike, key: str, section: dict[str, Any]) -> Path:
    """Set the refiner sidecar's ``key`` field (``"keypoints"``: the key-point noise, ``python -m
    linemark.eval.keypoints --write-sidecar``; ``"contact"``: the angled-row shift, ``python -m linemark.eval.contact
    --write-sidecar``), atomically; the rest is kept. The section must name this refiner file (``refiner_sha256``)
    and the network it was measured with (``network_sha256``), and hold valid values."""
    from linemark.net.sidecar import (
        contact_angled_outward,
        contact_refined_outward,
        keypoint_bias_share,
        keypoint_spread_std,
        keypoint_std,
    )

    if key not in ("keypoints", "contact"):
        raise ValueError(f"unknown refiner sidecar field {key!r}")
    d = read_refiner_sidecar(onnx_path)
    p = sidecar_path(onnx_path)
    if section.get("refiner_sha256") != d.get("onnx_sha256"):
        raise ModelError(f"{p}: the {key} calibration was measured with another refiner file (field 'refiner_sha256')")
    if not isinstance(section.get("network_sha256"), str):
        raise ModelError(f"{p}: field '{key}.network_sha256' (the network it was measured with) is missing")
    if key == "keypoints":
        keypoint_std(section, str(p))
        keypoint_bias_share(section, str(p))
        keypoint_spread_std(section, str(p))
    else:
        contact_angled_outward(section, str(p))
        contact_refined_outward(section, str(p))
    d[key] = section
    atomic_write_text(p, json.dumps(d, indent=1))
    return p


def write_calibration(network_path: str | os.PathLike, refiner: KeypointRefiner | None, key: str,
                      section: dict[str, Any]) -> Path:
    """Store a key-point calibration ``section`` (``key``: ``"keypoints"`` or ``"contact"``) measured with the
    network ``network_path``, and with ``refiner`` after it when given, where the pipeline takes it: the refiner's
    sidecar (:func:`write_refiner_calibration`, the section naming both files) or, without a refiner, the network's
    (:func:`~linemark.net.sidecar.write_keypoint_noise`, :func:`~linemark.net.sidecar.write_contact_calibration`);
    atomically, every other field kept. Returns the sidecar's path."""
    from linemark.net.sidecar import file_sha256, write_contact_calibration, write_keypoint_noise

    if key not in ("keypoints", "contact"):
        raise ValueError(f"unknown calibration field {key!r}")
    if refiner is not None:
        return write_refiner_calibration(refiner.path, key, {
            **section, "refiner_sha256": file_sha256(refiner.path), "network_sha256": file_sha256(network_path)})
    write = write_keypoint_noise if key == "keypoints" else write_contact_calibration
    return write(network_path, {**section, "onnx_sha256": file_sha256(network_path)})

"""The JSON sidecar of a shipped ONNX model (torch-free): what the runtime needs besides the graph.

``<model>.json``::

    {"format": "linemark.model", "version": 1, "config": {...NetConfig...},
     "inputs": {"fisheye": [4, 3, Hs, Ws], "bev": [1, 3, Hb, Wb]}, "outputs": {"seg_probs": [...], ...},
     "normalization": {"mean": [...], "std": [...], "scale": "x/255"}, "onnx_sha256": "...",
     "training": {"command": "...", "options": {...}, "metrics": {...}}, "provenance": {...},
     "calibration": {"class_weights": [1, ...], "onnx_sha256": "...", ...},     # optional, linemark calibrate
     "keypoints": {"keypoint_std_m": [F, R, L, R], "bias_share": b, "onnx_sha256": "...", ...},
                                                            # optional, python -m linemark.eval.keypoints
     "contact": {"angled_outward_m": d, "refined_outward_m": r, "onnx_sha256": "...", ...}}
                                                            # optional, python -m linemark.eval.contact

The last two calibrate the network's vehicle key points for the pipeline (``linemark.pipeline.resolve_config``):
their ground noise per camera and the share of it that is a bias of the car (``BackendConfig.car_bias_share``),
and how far the contact refinement lands inward of the true key point in angled rows
(``FittingConfig.contact_angled_outward_m``), and a key-point refiner's own points there
(``FittingConfig.contact_refined_outward_m``, in a refiner's sidecar). Each is measured on this ONNX file (its ``onnx_sha256``).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from linemark.errors import ModelError
from linemark.fileio import atomic_write_text
from linemark.net.registry import NetConfig

MODEL_FORMAT = "linemark.model"
MODEL_VERSION = 1


def sidecar_path(onnx_path: str | os.PathLike) -> Path:
    return Path(onnx_path).with_suffix(".json")


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_sidecar(onnx_path: str | os.PathLike, config: NetConfig, inputs: dict[str, list[int]],
                  outputs: dict[str, list[int]], training: dict[str, Any] | None = None,
                  provenance: dict[str, Any] | None = None) -> Path:
    d = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "config": config.to_dict(), "inputs": inputs,
         "outputs": outputs, "normalization": {"mean": list(config.mean), "std": list(config.std), "scale": "x/255"},
         "onnx_sha256": file_sha256(onnx_path), "training": training or {}, "provenance": provenance or {}}
    p = sidecar_path(onnx_path)
    atomic_write_text(p, json.dumps(d, indent=1))
    return p


def write_calibration(onnx_path: str | os.PathLike, calibration: dict[str, Any] | None) -> Path:
    """Set (or with None remove) the sidecar's ``"calibration"`` field, atomically; the rest is kept as it is.
    The calibration must have been fitted on this ONNX file (its ``onnx_sha256``)."""
    d = read_sidecar(onnx_path)
    p = sidecar_path(onnx_path)
    if calibration is None:
        d.pop("calibration", None)
    else:
        if calibration.get("onnx_sha256") != d.get("onnx_sha256"):
            raise ModelError(f"{p}: the calibration was fitted on another model file (field 'onnx_sha256')")
        d["calibration"] = calibration
    atomic_write_text(p, json.dumps(d, indent=1))
    return p


def write_keypoint_noise(onnx_path: str | os.PathLike, keypoints: dict[str, Any]) -> Path:
    """Set the sidecar's ``"keypoints"`` field (the vehicle key points' ground noise per camera,
    ``python -m linemark.eval.keypoints --write-sidecar``), atomically; the rest is kept as it is. It must have
    been measured on this ONNX file (its ``onnx_sha256``) and hold ``keypoint_std_m``: four stds > 0."""
    d = read_sidecar(onnx_path)
    p = sidecar_path(onnx_path)
    if keypoints.get("onnx_sha256") != d.get("onnx_sha256"):
        raise ModelError(f"{p}: the key-point noise was measured on another model file (field 'onnx_sha256')")
    keypoint_std(keypoints, str(p))
    keypoint_bias_share(keypoints, str(p))
    d["keypoints"] = keypoints
    atomic_write_text(p, json.dumps(d, indent=1))
    return p


def keypoint_std(keypoints: dict[str, Any] | None, where: str) -> tuple[float, float, float, float] | None:
    """The ``keypoint_std_m`` (front, rear, left, right; m) of a sidecar's ``"keypoints"`` field, None without
    one; :class:`ModelError` naming the file and field when it is not four stds > 0."""
    if keypoints is None:
        return None
    v = keypoints.get("keypoint_std_m") if isinstance(keypoints, dict) else None
    if not (isinstance(v, list) and len(v) == 4 and all(isinstance(x, int | float) and x > 0 for x in v)):
        raise ModelError(f"{where}: field 'keypoints.keypoint_std_m' must be four stds > 0 (front, rear, left, right), got {v!r}")
    return tuple(float(x) for x in v)


def keypoint_spread_std(keypoints: dict[str, Any] | None, where: str) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The ``spread_std`` table of a sidecar's ``"keypoints"`` field as ((x_m ...), (std_m ...)), None without one:
    a key point's ground noise (std, m) against its spread times the ground's lateral metres per camera pixel
    there (``x_m``, m; strictly increasing, >= 0), interpolated linearly and held at the ends
    (``FittingConfig.keypoint_spread_std``); :class:`ModelError` naming the file and field when it is malformed."""
    v = keypoints.get("spread_std") if isinstance(keypoints, dict) else None
    if v is None:
        return None

    def nums(key: str, lo: float, strict_lo: bool) -> list[float] | None:
        xs = v.get(key) if isinstance(v, dict) else None
        if not (isinstance(xs, list) and len(xs) >= 2
                and all(isinstance(x, int | float) and not isinstance(x, bool) and (x > lo if strict_lo else x >= lo)
                        for x in xs)):
            return None
        return [float(x) for x in xs]

    x, sd = nums("x_m", 0.0, False), nums("std_m", 0.0, True)
    if x is None or sd is None or len(x) != len(sd) or any(b <= a for a, b in zip(x, x[1:], strict=False)):
        raise ModelError(f"{where}: field 'keypoints.spread_std' must hold 'x_m' (>= 2 strictly increasing "
                         f"numbers >= 0) and 'std_m' (as many numbers > 0), got {v!r}")
    return tuple(x), tuple(sd)


def keypoint_bias_share(keypoints: dict[str, Any] | None, where: str) -> float | None:
    """The ``bias_share`` of a sidecar's ``"keypoints"`` field (the share of the key points' mean square
    lateral error that is a bias of the (car, camera) pair), None without one; :class:`ModelError` naming the
    file and field when it is not a number in [0, 1]."""
    v = keypoints.get("bias_share") if isinstance(keypoints, dict) else None
    if v is None:
        return None
    if not (isinstance(v, int | float) and not isinstance(v, bool) and 0.0 <= v <= 1.0):
        raise ModelError(f"{where}: field 'keypoints.bias_share' must be a number in [0, 1], got {v!r}")
    return float(v)


def contact_angled_outward(contact: dict[str, Any] | None, where: str) -> float | None:
    """The ``angled_outward_m`` of a sidecar's ``"contact"`` field (m the refined cars of angled rows are moved
    outward), None without one; :class:`ModelError` naming the file and field when it is not a number in
    [0, 1)."""
    if contact is None:
        return None
    v = contact.get("angled_outward_m") if isinstance(contact, dict) else None
    if not (isinstance(v, int | float) and not isinstance(v, bool) and 0.0 <= v < 1.0):
        raise ModelError(f"{where}: field 'contact.angled_outward_m' must be a number in [0, 1) m, got {v!r}")
    return float(v)


def contact_refined_outward(contact: dict[str, Any] | None, where: str) -> float | None:
    """The ``refined_outward_m`` of a sidecar's ``"contact"`` field (m the key-point refiner's cars of angled rows
    are moved outward, ``FittingConfig.contact_refined_outward_m``), None without one (the field is optional: a
    calibration written before session 36 lacks it); :class:`ModelError` naming the file and field when it is not
    a number in [0, 1)."""
    if not isinstance(contact, dict) or "refined_outward_m" not in contact:
        return None
    v = contact["refined_outward_m"]
    if not (isinstance(v, int | float) and not isinstance(v, bool) and 0.0 <= v < 1.0):
        raise ModelError(f"{where}: field 'contact.refined_outward_m' must be a number in [0, 1) m, got {v!r}")
    return float(v)


def write_contact_calibration(onnx_path: str | os.PathLike, contact: dict[str, Any]) -> Path:
    """Set the sidecar's ``"contact"`` field (``python -m linemark.eval.contact --perception net
    --write-sidecar``), atomically; the rest is kept as it is. It must have been measured on this ONNX file
    (its ``onnx_sha256``) and hold ``angled_outward_m``."""
    d = read_sidecar(onnx_path)
    p = sidecar_path(onnx_path)
    if contact.get("onnx_sha256") != d.get("onnx_sha256"):
        raise ModelError(f"{p}: the contact calibration was measured on another model file (field 'onnx_sha256')")
    contact_angled_outward(contact, str(p))
    contact_refined_outward(contact, str(p))
    d["contact"] = contact
    atomic_write_text(p, json.dumps(d, indent=1))
    return p


def read_json_sidecar(onnx_path: str | os.PathLike, fmt: str, version: int, missing: str) -> dict[str, Any]:
    """The JSON sidecar of ``onnx_path`` with its ``format`` ``fmt`` and ``version`` checked; :class:`ModelError`
    naming the file and field when unusable (``missing``: what to say when there is none)."""
    p = sidecar_path(onnx_path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise ModelError(f"{p}: {missing}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelError(f"{p}: not valid JSON ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != fmt:
        raise ModelError(f"{p}: field 'format' must be '{fmt}'")
    if d.get("version") != version:
        raise ModelError(f"{p}: field 'version' is {d.get('version')!r}, this LineMark reads {version}")
    return d


def read_sidecar(onnx_path: str | os.PathLike) -> dict[str, Any]:
    """The sidecar of ``onnx_path``; :class:`ModelError` naming the file and field when unusable."""
    p = sidecar_path(onnx_path)
    d = read_json_sidecar(onnx_path, MODEL_FORMAT, MODEL_VERSION,
                          "model sidecar not found (export writes it next to the .onnx)")
    for key in ("config", "inputs", "outputs"):
        if not isinstance(d.get(key), dict):
            raise ModelError(f"{p}: field '{key}' is missing or not an object")
    return d

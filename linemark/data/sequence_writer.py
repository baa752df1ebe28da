"""Writing a sequence folder (the reader is :mod:`linemark.data.sequence`).

Every file is written atomically (temporary file + rename), so a killed writer never leaves a torn
file under a final name; ``sequence.json`` says ``"complete": false`` until :meth:`SequenceWriter.close`.
A folder that already holds a *different* sequence (other meta, rig or BEV spec), or unrelated files,
is refused unless ``force``; with ``force`` only the files of the old sequence are removed.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from linemark.data.frame_io import JPEG_QUALITY, SEQUENCE_VERSION, EncodedFrame, encode_frame
from linemark.data.ground_truth import FrameGroundTruth
from linemark.errors import SequenceError
from linemark.fileio import atomic_write_text
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, CameraName, Rig

SEQUENCE_FORMAT = "linemark.sequence"
ODOMETRY_FORMAT = "linemark.odometry"
_OWN_ENTRIES = ("sequence.json", "rig.json", "odometry.json", "images", "gt")
_FLUSH_EVERY = 100


def frame_stem(i: int) -> str:
    return f"{int(i):06d}"


def bev_spec_to_dict(spec: BevSpec) -> dict[str, Any]:
    return {"height_px": spec.height_px, "width_px": spec.width_px, "m_per_px": spec.m_per_px,
            "ego_u": spec.ego_u, "ego_v": spec.ego_v}


def bev_spec_from_dict(d: Any, source: Path | str) -> BevSpec:
    try:
        return BevSpec(int(d["height_px"]), int(d["width_px"]), float(d["m_per_px"]),
                       ego_u=float(d["ego_u"]), ego_v=float(d["ego_v"]))
    except (KeyError, TypeError, ValueError):
        raise SequenceError(f"{source}: field 'bev_spec' must hold height_px, width_px, m_per_px, ego_u, ego_v") from None


def _write_fast(path: Path, data: bytes) -> None:
    """Atomic (tmp + rename) without fsync: frame files are many and re-creatable."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _identity(d: dict[str, Any]) -> str:
    keys = ("meta", "image_size", "image_ext", "bev_spec", "has_ground_truth")
    return json.dumps({k: d.get(k) for k in keys}, sort_keys=True)


def _identity_fields(meta: dict[str, Any], image_size, image_ext: str, bev_spec: BevSpec,
                     has_ground_truth: bool) -> dict[str, Any]:
    """The header fields of a sequence that make its identity (:func:`_identity`), as the writer stores them."""
    return {"meta": json.loads(json.dumps(meta)), "image_size": list(image_size), "image_ext": image_ext,
            "bev_spec": bev_spec_to_dict(bev_spec), "has_ground_truth": bool(has_ground_truth)}


def folder_state(path: str | os.PathLike, meta: dict[str, Any], image_size: tuple[int, int], bev_spec: BevSpec,
                 num_frames: int, image_ext: str = ".jpg", has_ground_truth: bool = True) -> str:
    """What the folder ``path`` holds against the sequence a :class:`SequenceWriter` with these arguments would
    write: ``"absent"`` (no folder or an empty one), ``"complete"`` (that sequence, marked complete with
    ``num_frames`` frames), ``"incomplete"`` (that sequence, unfinished: a writer may overwrite it) or
    ``"other"`` (another sequence, or files that are not one: a writer needs ``force``). The identity is what
    decides whether a writer may overwrite a folder: ``meta``, image size and format, BEV, ground truth."""
    root = Path(path)
    if not root.is_dir() or not any(root.iterdir()):
        return "other" if root.exists() and not root.is_dir() else "absent"
    try:
        old = json.loads((root / "sequence.json").read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return "other"
    want = _identity_fields(meta, image_size, image_ext, bev_spec, has_ground_truth)
    if not isinstance(old, dict) or _identity(old) != _identity(want):
        return "other"
    return "complete" if old.get("complete") is True and old.get("num_frames") == num_frames else "incomplete"


class SequenceWriter:
    """Write frames one by one: ``write_frame(images, timestamp_s, T_world_ego, gt)``, then ``close()``.

    ``images``: dict CameraName -> (H, W, 3) uint8 RGB (or a list in CAMERA_ORDER) at the rig's
    image size. ``image_ext``: '.jpg' (quality ``jpeg_quality``) or '.png' (lossless).
    """

    def __init__(self, path: str | os.PathLike, rig: Rig, bev_spec: BevSpec | None, meta: dict[str, Any],
                 force: bool = False, image_ext: str = ".jpg", jpeg_quality: int = JPEG_QUALITY,
                 has_ground_truth: bool = True, name: str | None = None) -> None:
        if image_ext not in (".jpg", ".png"):
            raise SequenceError(f"{path}: image_ext must be '.jpg' or '.png', got {image_ext!r}")
        self.root = Path(path)
        self.rig = rig
        self.bev_spec = bev_spec if bev_spec is not None else BevSpec()
        sizes = {tuple(c.image_size) for c in rig}
        if len(sizes) != 1:
            raise SequenceError(f"{path}: all rig cameras must share one image size, got {sorted(sizes)}")
        self.image_size: tuple[int, int] = sizes.pop()  # type: ignore[assignment]
        self.image_ext = image_ext
        self.jpeg_quality = jpeg_quality
        ident = _identity_fields(meta, self.image_size, image_ext, self.bev_spec, has_ground_truth)
        self.header: dict[str, Any] = {          # (the key order of sequence.json)
            "format": SEQUENCE_FORMAT, "version": SEQUENCE_VERSION, "name": name or self.root.name,
            "num_frames": 0, "complete": False, "image_size": ident["image_size"], "image_ext": image_ext,
            "cameras": [c.value for c in CAMERA_ORDER], "has_ground_truth": ident["has_ground_truth"],
            "bev_spec": ident["bev_spec"], "meta": ident["meta"],
        }
        self._prepare_folder(force)
        self._timestamps: list[float] = []
        self._poses: list[list[list[float]] | None] = []
        self._closed = False
        rig.save(self.root / "rig.json")
        self._flush()

    def _prepare_folder(self, force: bool) -> None:
        root = self.root
        if root.exists() and not root.is_dir():
            raise SequenceError(f"{root}: output path exists and is not a folder")
        h = self.header
        state = folder_state(root, h["meta"], self.image_size, self.bev_spec, 0, h["image_ext"],
                             h["has_ground_truth"])
        if state != "absent":
            if state == "other" and not force:
                what = "a different sequence" if (root / "sequence.json").is_file() else "other files"
                raise SequenceError(f"{root}: output folder already holds {what} (field 'meta' differs); "
                                    f"use --force to overwrite")
            for entry in _OWN_ENTRIES:
                p = root / entry
                if p.is_dir():
                    shutil.rmtree(p)
                elif p.exists():
                    p.unlink()
        for cam in CAMERA_ORDER:
            (root / "images" / cam.value).mkdir(parents=True, exist_ok=True)
        if self.header["has_ground_truth"]:
            (root / "gt").mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ frames
    @property
    def num_frames(self) -> int:
        return len(self._timestamps)

    def encode_frame(self, images: dict[CameraName, np.ndarray] | list[np.ndarray],
                     gt: FrameGroundTruth | None = None) -> EncodedFrame:
        """Check and encode one frame's files (no disk access; picklable, so workers can do it)."""
        return encode_frame(images, gt, self.image_size, self.bev_spec.shape, self.image_ext, self.jpeg_quality,
                            bool(self.header["has_ground_truth"]), str(self.root))

    def write_frame(self, images: dict[CameraName, np.ndarray] | list[np.ndarray], timestamp_s: float,
                    T_world_ego: np.ndarray | None = None, gt: FrameGroundTruth | None = None) -> int:
        """Append one frame; returns its index."""
        return self.write_encoded(self.encode_frame(images, gt), timestamp_s, T_world_ego)

    def write_encoded(self, enc: EncodedFrame, timestamp_s: float, T_world_ego: np.ndarray | None = None) -> int:
        """Append one frame encoded by :meth:`encode_frame` / :func:`encode_frame`; returns its index."""
        if self._closed:
            raise SequenceError(f"{self.root}: writer is closed")
        i = self.num_frames
        if self._timestamps and not timestamp_s > self._timestamps[-1]:
            raise SequenceError(f"{self.root}: frame {i} field 'timestamp_s' {timestamp_s} does not increase")
        if enc.image_ext != self.image_ext:
            raise SequenceError(f"{self.root}: frame {i} encoded as {enc.image_ext}, sequence uses {self.image_ext}")
        stem = frame_stem(i)
        for cam in CAMERA_ORDER:
            _write_fast(self.root / "images" / cam.value / f"{stem}{self.image_ext}", enc.images[cam])
        if self.header["has_ground_truth"]:
            _write_fast(self.root / "gt" / f"{stem}_mask.png", enc.mask_png)  # type: ignore[arg-type]
            _write_fast(self.root / "gt" / f"{stem}.json", enc.gt_json)  # type: ignore[arg-type]
        self._timestamps.append(float(timestamp_s))
        ok = T_world_ego is not None and np.all(np.isfinite(T_world_ego))
        self._poses.append(np.round(np.asarray(T_world_ego, float), 9).tolist() if ok else None)
        if self.num_frames % _FLUSH_EVERY == 0:
            self._flush()
        return i

    def _flush(self, complete: bool = False) -> None:
        odo = {"format": ODOMETRY_FORMAT, "version": SEQUENCE_VERSION, "frame": "T_world_ego",
               "timestamps_s": self._timestamps if hasattr(self, "_timestamps") else [],
               "T_world_ego": self._poses if hasattr(self, "_poses") else []}
        atomic_write_text(self.root / "odometry.json", json.dumps(odo, separators=(",", ":")))
        self.header["num_frames"] = self.num_frames if hasattr(self, "_timestamps") else 0
        self.header["complete"] = complete
        atomic_write_text(self.root / "sequence.json", json.dumps(self.header, indent=2))

    def close(self) -> Path:
        if not self._closed:
            self._flush(complete=True)
            self._closed = True
        return self.root

    def __enter__(self) -> SequenceWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._flush(complete=False)

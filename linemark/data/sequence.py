"""The LineMark sequence format: one folder per recording, shared by real and synthetic data.

Layout (full description and field reference in ``docs/sequence_format.md``)::

    <seq>/sequence.json                 format "linemark.sequence", version, num_frames, image size, meta
    <seq>/rig.json                      the rig (linemark.geometry.rig)
    <seq>/odometry.json                 format "linemark.odometry": timestamps_s, T_world_ego (4x4 or null)
    <seq>/images/<camera>/<i:06d>.jpg   RGB frames per camera (.jpg or .png), or images/<camera>.<video>
    <seq>/gt/<i:06d>.json               optional ground truth (format "linemark.frame_gt")
    <seq>/gt/<i:06d>_mask.png           BEV class mask at sequence.json's bev_spec (tEXt format/version)

:class:`Sequence` is lazy (opening lists files; nothing is decoded) and validates on open: malformed
metadata raises :class:`~linemark.errors.SequenceError` naming file and field; missing or corrupt frame
files are collected in :attr:`Sequence.report` and only the affected frames fail to read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from linemark.data.frame_io import IMAGE_EXTS, VIDEO_EXTS, VideoStream, looks_intact, read_image
from linemark.data.ground_truth import FrameGroundTruth, GtLine, GtVehicle
from linemark.data.sequence_writer import (
    ODOMETRY_FORMAT,
    SEQUENCE_FORMAT,
    SEQUENCE_VERSION,
    SequenceWriter,
    bev_spec_from_dict,
    frame_stem,
)
from linemark.errors import ImageError, LineMarkError, SequenceError
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, CameraName, Rig

__all__ = ["Frame", "FrameGroundTruth", "GtLine", "GtVehicle", "Sequence", "SequenceWriter"]


@dataclass(frozen=True)
class Frame:
    """One synchronised capture: ``images`` (H, W, 3) uint8 RGB keyed by camera (CAMERA_ORDER),
    ``T_world_ego`` (4, 4) or None where odometry is missing, ``gt`` or None."""

    index: int
    timestamp_s: float
    images: dict[CameraName, np.ndarray]
    T_world_ego: np.ndarray | None
    gt: FrameGroundTruth | None

    def images_list(self) -> list[np.ndarray]:
        """The four images in CAMERA_ORDER (the stitcher's and the network's input order)."""
        return [self.images[c] for c in CAMERA_ORDER]


def _load_json(path: Path, what: str) -> dict[str, Any]:
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise SequenceError(f"{path}: file not found ({what})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SequenceError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(d, dict):
        raise SequenceError(f"{path}: top level must be a JSON object")
    return d


def _check_header(d: dict[str, Any], path: Path, fmt: str, version: int) -> None:
    if d.get("format") != fmt:
        raise SequenceError(f"{path}: field 'format' is {d.get('format')!r}, expected '{fmt}'")
    if d.get("version") != version:
        raise SequenceError(f"{path}: field 'version' is {d.get('version')!r}, this LineMark reads {version}")


class Sequence:
    """A sequence folder opened for reading. Use :meth:`open`; index with ``seq[i]``."""

    def __init__(self, root: Path, header: dict[str, Any], rig: Rig, timestamps_s: np.ndarray,
                 poses: np.ndarray, files: dict[CameraName, list[str | None]],
                 videos: dict[CameraName, VideoStream], bev_spec: BevSpec | None, report: list[str]) -> None:
        self.root = root
        self.header = header
        self.rig = rig
        self.timestamps_s = timestamps_s
        self.poses = poses
        self.bev_spec = bev_spec if bev_spec is not None else BevSpec()
        self.report = report
        self._files = files
        self._videos = videos
        self.has_ground_truth = bool(header.get("has_ground_truth", False))

    # ------------------------------------------------------------------ open / validate
    @classmethod
    def open(cls, path: str | os.PathLike, check_files: bool | None = None) -> Sequence:
        """Open and validate ``path``. ``check_files`` also verifies every image's magic bytes at both
        ends (one open per file); by default it does so for sequences of up to 2000 frames and leaves
        larger ones to :meth:`verify`. Missing or corrupt files go to :attr:`report`."""
        root = Path(path)
        if not root.is_dir():
            raise SequenceError(f"{root}: not a sequence folder (does not exist)")
        seq_path = root / "sequence.json"
        header = _load_json(seq_path, "the sequence header")
        _check_header(header, seq_path, SEQUENCE_FORMAT, SEQUENCE_VERSION)
        n = header.get("num_frames")
        if not isinstance(n, int) or n < 0:
            raise SequenceError(f"{seq_path}: field 'num_frames' must be an integer >= 0, got {n!r}")
        try:
            size = tuple(int(x) for x in header["image_size"])
            assert len(size) == 2 and min(size) > 0
        except (KeyError, TypeError, ValueError, AssertionError):
            raise SequenceError(f"{seq_path}: field 'image_size' must be [width, height] > 0") from None
        report: list[str] = []
        if not header.get("complete", True):
            report.append(f"{seq_path}: the writer did not finish (field 'complete' is false)")
        rig = Rig.load(root / "rig.json")
        for cam in rig:
            if tuple(cam.image_size) != size:
                raise SequenceError(f"{root / 'rig.json'}: camera '{cam.name}' image_size {list(cam.image_size)} "
                                    f"differs from sequence.json field 'image_size' {list(size)}")
        bev_spec = bev_spec_from_dict(header.get("bev_spec"), seq_path) if header.get("bev_spec") else None
        if header.get("has_ground_truth") and bev_spec is None:
            raise SequenceError(f"{seq_path}: field 'bev_spec' is required when 'has_ground_truth' is true")
        timestamps, poses = cls._read_odometry(root / "odometry.json", n)
        check = n <= 2000 if check_files is None else bool(check_files)
        files, videos = cls._scan_images(root, n, str(header.get("image_ext", ".jpg")), check, report)
        if header.get("has_ground_truth"):
            gt_dir = root / "gt"
            names = set(os.listdir(gt_dir)) if gt_dir.is_dir() else set()
            missing = [i for i in range(n) if f"{frame_stem(i)}.json" not in names or f"{frame_stem(i)}_mask.png" not in names]
            if missing:
                report.append(f"{gt_dir}: ground truth missing for {len(missing)} frame(s): {_ranges(missing)}")
        return cls(root, header, rig, timestamps, poses, files, videos, bev_spec, report)

    @staticmethod
    def _read_odometry(path: Path, n: int) -> tuple[np.ndarray, np.ndarray]:
        d = _load_json(path, "timestamps and odometry")
        _check_header(d, path, ODOMETRY_FORMAT, SEQUENCE_VERSION)
        try:
            ts = np.asarray(d["timestamps_s"], dtype=np.float64).reshape(-1)
        except (KeyError, TypeError, ValueError):
            raise SequenceError(f"{path}: field 'timestamps_s' must be a list of {n} numbers") from None
        if len(ts) != n or not np.all(np.isfinite(ts)):
            raise SequenceError(f"{path}: field 'timestamps_s' holds {len(ts)} values for num_frames {n} (or NaN)")
        if n > 1 and np.any(np.diff(ts) <= 0):
            raise SequenceError(f"{path}: field 'timestamps_s' must increase strictly")
        raw = d.get("T_world_ego", [None] * n)
        if not isinstance(raw, list) or len(raw) != n:
            raise SequenceError(f"{path}: field 'T_world_ego' must be a list of {n} 4x4 matrices or null")
        poses = np.full((n, 4, 4), np.nan)
        try:
            poses[:] = np.asarray(raw, dtype=np.float64).reshape(n, 4, 4)  # fast path: no gaps
            return ts, poses
        except (TypeError, ValueError):
            pass
        for i, T in enumerate(raw):
            if T is None:
                continue
            try:
                poses[i] = np.asarray(T, dtype=np.float64).reshape(4, 4)
            except (TypeError, ValueError):
                raise SequenceError(f"{path}: field 'T_world_ego[{i}]' is not a 4x4 matrix or null") from None
        return ts, poses

    @staticmethod
    def _scan_images(root: Path, n: int, ext: str, check: bool, report: list[str]):
        files: dict[CameraName, list[str | None]] = {}
        videos: dict[CameraName, VideoStream] = {}
        img_root = root / "images"
        for cam in CAMERA_ORDER:
            folder = img_root / cam.value
            video = next((img_root / f"{cam.value}{e}" for e in VIDEO_EXTS if (img_root / f"{cam.value}{e}").is_file()), None)
            if not folder.is_dir() and video is not None:
                vs = VideoStream(video)
                videos[cam] = vs
                if vs.num_frames < n:
                    report.append(f"{video}: video holds {vs.num_frames} of {n} frames")
                continue
            present: set[str] = set(os.listdir(folder)) if folder.is_dir() else set()
            lst: list[str | None] = []
            missing, corrupt = [], []
            others = [e for e in IMAGE_EXTS if e != ext]
            base = str(folder) + os.sep
            for i in range(n):
                stem = f"{i:06d}"
                name = stem + ext
                if name not in present:
                    name = next((stem + e for e in others if stem + e in present), None)
                if name is None:
                    missing.append(i)
                    lst.append(None)
                elif check and not looks_intact(Path(base + name)):
                    corrupt.append(i)
                    lst.append(None)
                else:
                    lst.append(base + name)
            files[cam] = lst
            if missing:
                report.append(f"{folder}: camera '{cam.value}' is missing {len(missing)} frame(s): {_ranges(missing)}")
            if corrupt:
                report.append(f"{folder}: camera '{cam.value}' has {len(corrupt)} corrupt image(s): {_ranges(corrupt)}")
        return files, videos

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.timestamps_s)

    @property
    def meta(self) -> dict[str, Any]:
        return dict(self.header.get("meta", {}))

    @property
    def name(self) -> str:
        return str(self.header.get("name", self.root.name))

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(self.header["image_size"])  # type: ignore[return-value]

    def _index(self, i: int) -> int:
        n = len(self)
        j = int(i) + n if int(i) < 0 else int(i)
        if not 0 <= j < n:
            raise IndexError(f"frame {i} out of range for a sequence of {n} frames")
        return j

    def is_intact(self, i: int) -> bool:
        """True when every camera's image of frame ``i`` is present and looked intact on open."""
        j = self._index(i)
        return all(cam in self._videos and j < self._videos[cam].num_frames or
                   (cam in self._files and self._files[cam][j] is not None) for cam in CAMERA_ORDER)

    def verify(self, progress: bool = False) -> list[str]:
        """Check every image file's magic bytes now (what :meth:`open` skips for long sequences);
        corrupt files are added to :attr:`report` and their frames stop counting as intact."""
        it = [(cam, i) for cam in self._files for i, p in enumerate(self._files[cam]) if p is not None]
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc="verify", unit="file")
        bad: dict[CameraName, list[int]] = {}
        for cam, i in it:
            if not looks_intact(Path(self._files[cam][i])):  # type: ignore[arg-type]
                bad.setdefault(cam, []).append(i)
                self._files[cam][i] = None
        for cam, idx in bad.items():
            self.report.append(f"{self.root / 'images' / cam.value}: camera '{cam.value}' has {len(idx)} corrupt "
                               f"image(s): {_ranges(idx)}")
        return self.report

    @property
    def intact_frames(self) -> list[int]:
        return [i for i in range(len(self)) if self.is_intact(i)]

    def image(self, i: int, camera: CameraName | str) -> np.ndarray:
        """(H, W, 3) uint8 RGB of one camera; ImageError naming the file if missing or corrupt."""
        j, cam = self._index(i), CameraName(camera)
        if cam in self._videos:
            img = self._videos[cam].read(j)
            src = str(self._videos[cam].path)
        else:
            p = self._files[cam][j]
            if p is None:
                raise ImageError(f"{self.root / 'images' / cam.value}: frame {j} of camera '{cam.value}' is missing or corrupt")
            img = read_image(Path(p))
            src = p
        w, h = self.image_size
        if img.shape != (h, w, 3):
            raise ImageError(f"{src}: image is {img.shape[1]}x{img.shape[0]}, sequence.json field 'image_size' says {w}x{h}")
        return img

    def images(self, i: int) -> dict[CameraName, np.ndarray]:
        return {cam: self.image(i, cam) for cam in CAMERA_ORDER}

    def pose(self, i: int) -> np.ndarray | None:
        T = self.poses[self._index(i)]
        return None if np.isnan(T).any() else T.copy()

    def ground_truth(self, i: int) -> FrameGroundTruth | None:
        if not self.has_ground_truth:
            return None
        j = self._index(i)
        stem = self.root / "gt" / frame_stem(j)
        jp, mp = stem.with_suffix(".json"), Path(f"{stem}_mask.png")
        d = _load_json(jp, "frame ground truth")
        mask = read_image(mp, grey=True)
        if mask.shape != self.bev_spec.shape:
            raise SequenceError(f"{mp}: mask is {mask.shape[1]}x{mask.shape[0]}, sequence.json field 'bev_spec' "
                                f"says {self.bev_spec.width_px}x{self.bev_spec.height_px}")
        if mask.max(initial=0) > 3:
            raise SequenceError(f"{mp}: mask holds class id {int(mask.max())}, expected 0..3 (MaskClass)")
        return FrameGroundTruth.from_dict(d, mask, str(jp))

    def __getitem__(self, i: int) -> Frame:
        j = self._index(i)
        return Frame(j, float(self.timestamps_s[j]), self.images(j), self.pose(j), self.ground_truth(j))

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def iter_intact(self):
        """Frames whose images are all readable (skips the ones listed in :attr:`report`)."""
        for i in self.intact_frames:
            try:
                yield self[i]
            except LineMarkError:
                continue

    def __repr__(self) -> str:
        return (f"Sequence({str(self.root)!r}, frames={len(self)}, size={self.image_size}, "
                f"gt={self.has_ground_truth}, problems={len(self.report)})")


def _ranges(idx: list[int], limit: int = 8) -> str:
    """[1,2,3,7] -> '1-3, 7' (at most ``limit`` runs)."""
    runs: list[tuple[int, int]] = []
    for i in idx:
        if runs and i == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    txt = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:limit])
    return txt + (f", ... ({len(runs) - limit} more runs)" if len(runs) > limit else "")

"""The shared label store of one sequence: one JSON + one mask PNG per frame, autosaved atomically.

Every edit goes through :meth:`LabelStore.apply` under one lock: the frame's labels are read (from the
cache, re-checked against the file on disk), the pure edit function from :mod:`labels` is applied,
the revision is bumped and both files are written with ``linemark.fileio.atomic_write_bytes``
(temporary file, fsync, rename), mask first then JSON. A crash or a kill at any moment therefore
loses at most the edit in flight; the JSON is the source of truth and the mask is derived from it.

Conflicts are detected, never resolved silently:
  * between clients of one server, by the per-object ``rev`` (see :mod:`labels`) and, for undo, by
    the frame revision the undone edit produced;
  * between processes (two servers on one folder), by comparing the file's revision on disk with
    the revision this store last read or wrote before every write; the check and the write happen
    under the folder's lock file (``linemark.fileio.file_lock``, POSIX ``flock``), so two servers can
    never both pass the check for one revision and one of the edits be lost.

A label file that does not parse (e.g. edited by hand into invalid JSON) is reported and its frame
becomes read-only: the file is never overwritten and the rest of the sequence stays editable.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from annotations import LabelSchema
from linemark.fileio import atomic_write_bytes, atomic_write_text, file_lock
from linemark.geometry.bev import BevSpec
from linemark_studio.labels import (
    ConflictError,
    FrameLabels,
    LabelError,
    labels_from_dict,
    labels_to_dict,
    rasterise_mask,
)

log = logging.getLogger("linemark_studio.labels")

Listener = Callable[[int, FrameLabels, str], None]  # (frame, labels, origin client id or "")


def frame_stem(frame: int) -> str:
    return f"frame_{frame:06d}"


@dataclass(frozen=True)
class Progress:
    """Per-sequence annotation progress: frames with labels, reviewed (accepted/rejected), remaining."""

    total: int
    labelled: int
    accepted: int
    rejected: int
    broken: int

    @property
    def reviewed(self) -> int:
        return self.accepted + self.rejected

    @property
    def remaining(self) -> int:
        return self.total - self.labelled

    def text(self) -> str:
        return (f"labelled {self.labelled}/{self.total} · reviewed {self.reviewed} "
                f"(accepted {self.accepted}, rejected {self.rejected}) · remaining {self.remaining}"
                + (f" · unreadable {self.broken}" if self.broken else ""))


class LabelStore:
    """Labels of one sequence under ``root/<sequence>/``; thread-safe; notifies listeners on change."""

    def __init__(self, root: str | Path, sequence: str, schema: LabelSchema, spec: BevSpec, num_frames: int):
        self.folder = Path(root) / sequence
        self.sequence = sequence
        self.schema = schema
        self.spec = spec
        self.num_frames = int(num_frames)
        self._lock = threading.RLock()
        self._cache: dict[int, FrameLabels] = {}
        self._disk_rev: dict[int, int | None] = {}
        self._broken: dict[int, str] = {}
        self._listeners: list[Listener] = []
        self._scan()

    # ------------------------------------------------------------- paths
    def json_path(self, frame: int) -> Path:
        return self.folder / f"{frame_stem(frame)}.json"

    def mask_path(self, frame: int) -> Path:
        return self.folder / f"{frame_stem(frame)}_mask.png"

    @property
    def lock_path(self) -> Path:
        """The folder's lock file: held by every process for the check and the write of an edit."""
        return self.folder / ".labels.lock"

    def _check_frame(self, frame: int) -> int:
        frame = int(frame)
        if not 0 <= frame < self.num_frames:
            raise LabelError(f"{self.folder}: frame {frame} is outside 0..{self.num_frames - 1}")
        return frame

    # ------------------------------------------------------------- reading
    def _read_disk(self, frame: int) -> FrameLabels | None:
        """The frame's labels from disk (None if no file); marks the frame broken on a bad file."""
        p = self.json_path(frame)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise LabelError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno}); "
                             "frame is read-only until the file is fixed") from None
        lab = labels_from_dict(d, self.schema, str(p))
        if lab.frame != frame:
            raise LabelError(f"{p}: field 'frame' is {lab.frame}, expected {frame}")
        return lab

    def _load(self, frame: int) -> FrameLabels:
        try:
            lab = self._read_disk(frame)
        except LabelError as exc:
            if self._broken.get(frame) != str(exc):
                log.error("%s", exc)
            self._broken[frame] = str(exc)
            self._disk_rev[frame] = None
            lab = FrameLabels(frame=frame)
        else:
            self._broken.pop(frame, None)
            self._disk_rev[frame] = None if lab is None else lab.revision
            lab = lab or FrameLabels(frame=frame)
        self._cache[frame] = lab
        return lab

    def _scan(self) -> None:
        with self._lock:
            for f in range(self.num_frames):
                if self.json_path(f).exists():
                    self._load(f)

    def get(self, frame: int) -> FrameLabels:
        """The current labels of ``frame`` (empty labels if none; see :meth:`error` for bad files)."""
        frame = self._check_frame(frame)
        with self._lock:
            return self._cache.get(frame) or self._load(frame)

    def error(self, frame: int) -> str | None:
        """The message of the frame's unreadable label file, if any."""
        with self._lock:
            return self._broken.get(int(frame))

    def errors(self) -> dict[int, str]:
        with self._lock:
            return dict(self._broken)

    def reload(self, frame: int) -> FrameLabels:
        frame = self._check_frame(frame)
        with self._lock:
            lab = self._load(frame)
        self._notify(frame, lab, "")
        return lab

    # ------------------------------------------------------------- writing
    def add_listener(self, fn: Listener) -> None:
        self._listeners.append(fn)

    def _notify(self, frame: int, lab: FrameLabels, origin: str) -> None:
        for fn in list(self._listeners):
            try:
                fn(frame, lab, origin)
            except Exception:  # a broken view must not break saving
                log.exception("label listener failed")

    def _disk_revision(self, frame: int) -> int | None:
        p = self.json_path(frame)
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
            return int(d.get("revision", 0))
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, TypeError, ValueError, AttributeError):
            return -1

    def _write(self, lab: FrameLabels) -> None:
        mask = rasterise_mask(lab, self.spec, self.schema)
        ok, png = cv2.imencode(".png", mask)
        if not ok:
            raise LabelError(f"{self.mask_path(lab.frame)}: PNG encoding failed")
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.mask_path(lab.frame), png.tobytes())
        d = labels_to_dict(lab, self.sequence, self.spec, self.mask_path(lab.frame).name)
        atomic_write_text(self.json_path(lab.frame), json.dumps(d, indent=1))

    def apply(self, frame: int, edit: Callable[[FrameLabels], FrameLabels], origin: str = "",
              expect_revision: int | None = None) -> FrameLabels:
        """Apply the pure ``edit`` to the frame's labels, save atomically, notify; returns the new labels.

        Raises :class:`ConflictError` if the file on disk was changed by another process, if
        ``expect_revision`` is given and differs from the current revision, or if ``edit`` itself
        detects a stale object; :class:`LabelError` if the frame's file is unreadable.
        """
        frame = self._check_frame(frame)
        with self._lock, file_lock(self.lock_path):  # threads of this server, then other processes
            cur = self.get(frame)
            if frame in self._broken:
                raise LabelError(f"not saved: {self._broken[frame]}")
            on_disk = self._disk_revision(frame)
            if on_disk != self._disk_rev.get(frame):
                theirs = self._load(frame)
                self._notify(frame, theirs, "")
                raise ConflictError(f"{self.json_path(frame)}: changed on disk by another process "
                                    f"(revision {on_disk}, this server had {cur.revision}); reloaded, "
                                    "your edit was not applied")
            if expect_revision is not None and cur.revision != expect_revision:
                raise ConflictError(f"frame {frame}: labels changed since by another client (revision "
                                    f"{cur.revision}, expected {expect_revision}); not applied, nothing overwritten")
            new = edit(cur)
            new = replace(new, frame=frame, revision=cur.revision + 1)
            self._write(new)
            self._cache[frame] = new
            self._disk_rev[frame] = new.revision
        self._notify(frame, new, origin)
        return new

    def restore(self, frame: int, content: FrameLabels, expect_revision: int, origin: str = "") -> FrameLabels:
        """Replace the frame's content by ``content`` (undo/redo) if it is still at ``expect_revision``."""
        return self.apply(frame, lambda cur: replace(content, revision=cur.revision, next_id=max(cur.next_id, content.next_id)),
                          origin=origin, expect_revision=expect_revision)

    # ------------------------------------------------------------- queries
    def mask(self, frame: int) -> np.ndarray:
        """(H, W) uint8 label mask of ``frame`` (rasterised from the current labels)."""
        return rasterise_mask(self.get(frame), self.spec, self.schema)

    def labelled_frames(self) -> list[int]:
        with self._lock:
            return sorted(f for f, lab in self._cache.items() if not lab.is_empty or lab.review != "unlabelled")

    def progress(self) -> Progress:
        with self._lock:
            labs = list(self._cache.values())
            labelled = sum(1 for x in labs if not x.is_empty or x.review != "unlabelled")
            return Progress(total=self.num_frames, labelled=labelled,
                            accepted=sum(1 for x in labs if x.review == "accepted"),
                            rejected=sum(1 for x in labs if x.review == "rejected"), broken=len(self._broken))

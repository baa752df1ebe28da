"""Undo/redo: one stack per client across every kind of label edit (lines, boxes, strokes, review).

Each entry is a snapshot pair (labels before, labels after) of one frame. Undo restores ``before``
only if the frame is still at the revision the edit produced, so undoing never silently reverts
another client's later edit (a :class:`~linemark_studio.labels.ConflictError` says so instead).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from linemark_studio.labels import FrameLabels
from linemark_studio.labels_store import LabelStore


@dataclass(frozen=True)
class Edit:
    """``before``/``after``: the frame's content around the edit; ``revision``: where the frame stands now."""

    frame: int
    before: FrameLabels
    after: FrameLabels
    what: str
    revision: int


class History:
    """Undo/redo stack of one client (bounded to ``limit`` entries)."""

    def __init__(self, limit: int = 500):
        self._undo: list[Edit] = []
        self._redo: list[Edit] = []
        self._limit = limit
        self._lock = threading.Lock()
        self._last_rev: dict[int, int] = {}  # frame -> revision this client's last action left it at

    def record(self, frame: int, before: FrameLabels, after: FrameLabels, what: str) -> None:
        with self._lock:
            self._undo.append(Edit(frame, before, after, what, after.revision))
            self._last_rev[frame] = after.revision
            del self._undo[: -self._limit]
            self._redo.clear()

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def undo(self, store: LabelStore, origin: str = "") -> Edit | None:
        """Undo the last edit; returns it (None if the stack is empty). Raises ConflictError if stale."""
        with self._lock:
            if not self._undo:
                return None
            e = self._undo[-1]
            new = store.restore(e.frame, e.before, expect_revision=self._last_rev.get(e.frame, e.revision),
                                origin=origin)
            self._last_rev[e.frame] = new.revision
            self._undo.pop()
            self._redo.append(Edit(e.frame, e.before, e.after, e.what, new.revision))
            return e

    def redo(self, store: LabelStore, origin: str = "") -> Edit | None:
        with self._lock:
            if not self._redo:
                return None
            e = self._redo[-1]
            new = store.restore(e.frame, e.after, expect_revision=self._last_rev.get(e.frame, e.revision),
                                origin=origin)
            self._last_rev[e.frame] = new.revision
            self._redo.pop()
            self._undo.append(Edit(e.frame, e.before, e.after, e.what, new.revision))
            return e

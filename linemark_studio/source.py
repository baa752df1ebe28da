"""Where the studio's frames come from: an opened :class:`~linemark.data.sequence.Sequence`, with the
stitched BEV and display-sized fisheye images of each frame decoded once and cached (LRU).

Also the path policy for opening sequences from the UI: only folders under the roots given on the
command line, never a path with ``..`` (checked on the text, before any resolving).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from linemark.errors import LineMarkError
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, CameraName, Rig

log = logging.getLogger("linemark_studio.source")


class SourceError(LineMarkError):
    """A sequence cannot be opened (outside the allowed roots, ``..`` in the path, malformed)."""


def check_sequence_path(path: str | Path, roots: list[Path]) -> Path:
    """The resolved folder if ``path`` is an allowed sequence folder; :class:`SourceError` otherwise.

    Allowed: a path without ``..`` components that resolves (symlinks followed) to a folder at or
    below one of ``roots``. A relative path is taken relative to each root in turn.
    """
    text = str(path).strip()
    if not text:
        raise SourceError("sequence path: field 'path' is empty")
    if ".." in Path(text).parts or "\x00" in text:
        raise SourceError(f"{text}: sequence path must not contain '..'")
    if not roots:
        raise SourceError(f"{text}: no sequence roots were given on the command line; opening from the UI is off")
    candidates = [Path(text)] if Path(text).is_absolute() else [Path(r) / text for r in roots]
    for cand in candidates:
        real = cand.resolve()
        for r in roots:
            root = Path(r).resolve()
            if real == root or root in real.parents:
                if not real.is_dir():
                    raise SourceError(f"{cand}: not a folder")
                return real
    raise SourceError(f"{text}: outside the allowed sequence roots ({', '.join(str(r) for r in roots)})")


def list_sequences(roots: list[Path], max_depth: int = 2) -> list[Path]:
    """Sequence folders (holding ``sequence.json``) at most ``max_depth`` levels below the roots."""
    out: list[Path] = []
    for r in roots:
        r = Path(r)
        if not r.is_dir():
            continue
        frontier = [r]
        for _ in range(max_depth + 1):
            nxt = []
            for d in frontier:
                if (d / "sequence.json").is_file():
                    out.append(d)
                    continue
                try:
                    nxt.extend(sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")))
                except OSError:
                    pass
            frontier = nxt
    return sorted(set(out))


@dataclass(frozen=True)
class FrameData:
    """One decoded frame for the views.

    ``images``: full-size RGB per camera (None if the frame is unreadable); ``display``: the same
    resized to the display width; ``bev``: (H, W, 3) stitched BEV at ``bev_spec``; ``gt``: the
    frame's ground truth or None; ``error``: the one-line message when the frame is corrupt.
    """

    index: int
    timestamp_s: float
    images: dict[CameraName, np.ndarray] | None
    display: dict[CameraName, np.ndarray]
    bev: np.ndarray
    gt: object | None
    T_world_ego: np.ndarray | None
    error: str | None = None
    decode_ms: float = 0.0
    stitch_ms: float = 0.0


def _open_sequence(path: Path):
    from linemark.data.sequence import Sequence

    return Sequence.open(path)


def demo_sequence_path() -> Path:
    """Path of the built-in demo sequence (made on first use and cached by ``linemark.data.demo``)."""
    try:
        from linemark.data.demo import demo_sequence
    except ImportError as exc:
        raise SourceError(f"built-in demo: linemark.data.demo is not available ({exc})") from None
    path, _generated = demo_sequence()
    return Path(path)


class SequenceSource:
    """An opened sequence plus its stitcher and a small frame cache (thread-safe)."""

    def __init__(self, seq, display_width: int = 320, cache_frames: int = 4, view_cache_frames: int = 512):
        self.seq = seq
        self.path = Path(seq.root)
        self.name: str = seq.name
        self.rig: Rig = seq.rig
        self.bev_spec: BevSpec = seq.bev_spec
        self.image_size: tuple[int, int] = tuple(seq.image_size)
        w, h = self.image_size
        self.display_size = (int(display_width), max(1, int(round(display_width * h / w))))
        self._cache: OrderedDict[int, FrameData] = OrderedDict()
        self._cache_frames = cache_frames
        self._views: OrderedDict[int, FrameData] = OrderedDict()
        self._view_cache_frames = view_cache_frames
        self._lock = threading.Lock()
        self._stitcher = None
        self._visibility = None
        self._stitch_lock = threading.Lock()
        self.report: list[str] = list(getattr(seq, "report", []))

    @classmethod
    def open(cls, path: str | Path, **kw) -> SequenceSource:
        return cls(_open_sequence(Path(path)), **kw)

    def __len__(self) -> int:
        return len(self.seq)

    @property
    def stitcher(self):
        """The one ``Stitcher(rig, bev_spec)`` (the pipeline's default) of this sequence: its BEV is
        shown and is the network's input, so every frame is stitched once."""
        if self._stitcher is None:
            with self._stitch_lock:
                if self._stitcher is None:
                    from linemark.geometry.stitch import Stitcher

                    self._stitcher = Stitcher(self.rig, self.bev_spec)
        return self._stitcher

    @property
    def visibility(self):
        """The sequence's ``PaintVisibility`` (which paint its stitched BEV shows behind parked cars), from
        :attr:`stitcher`'s blend weights: built once, as ``linemark eval`` scores with it."""
        if self._visibility is None:
            from linemark.data.visibility import PaintVisibility

            vis = PaintVisibility(self.rig, self.bev_spec, self.stitcher)
            with self._stitch_lock:
                if self._visibility is None:
                    self._visibility = vis
        return self._visibility

    def frame(self, i: int) -> FrameData:
        """The decoded frame ``i`` (cached); a corrupt frame gives black images and ``error`` set."""
        i = int(i)
        with self._lock:
            fd = self._cache.get(i)
            if fd is not None:
                self._cache.move_to_end(i)
                return fd
        fd = self._decode(i)
        with self._lock:
            self._cache[i] = fd
            while len(self._cache) > self._cache_frames:
                self._cache.popitem(last=False)
            self._views[i] = replace(fd, images=None)
            while len(self._views) > self._view_cache_frames:
                self._views.popitem(last=False)
        return fd

    def view(self, i: int) -> FrameData:
        """Frame ``i`` for drawing only (display images, BEV, GT; ``images`` is None): cached for
        the whole sequence, so stepping through decoded frames costs no decoding."""
        i = int(i)
        with self._lock:
            fd = self._views.get(i)
            if fd is not None:
                self._views.move_to_end(i)
                return fd
        self.frame(i)
        with self._lock:
            return self._views[i]

    def is_decoded(self, i: int) -> bool:
        with self._lock:
            return int(i) in self._views

    def _decode(self, i: int) -> FrameData:
        dw, dh = self.display_size
        t0 = time.perf_counter()
        try:
            f = self.seq[i]
        except LineMarkError as exc:
            log.error("frame %d: %s", i, exc)
            blank = {c: np.zeros((dh, dw, 3), np.uint8) for c in CAMERA_ORDER}
            gt = None
            try:
                gt = self.seq.ground_truth(i)
            except LineMarkError:
                pass
            return FrameData(i, float(self.seq.timestamps_s[i]), None, blank,
                             np.zeros(self.bev_spec.shape + (3,), np.uint8), gt, None, error=str(exc))
        decode_ms = (time.perf_counter() - t0) * 1e3
        t1 = time.perf_counter()
        bev = self.stitcher.stitch(f.images)
        stitch_ms = (time.perf_counter() - t1) * 1e3
        display = {c: cv2.resize(f.images[c], (dw, dh), interpolation=cv2.INTER_AREA) for c in CAMERA_ORDER}
        return FrameData(i, f.timestamp_s, f.images, display, bev, f.gt, f.T_world_ego, decode_ms=decode_ms,
                         stitch_ms=stitch_ms)

    def display_scale(self) -> float:
        """Display pixels per full-image pixel."""
        return self.display_size[0] / self.image_size[0]

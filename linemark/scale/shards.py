"""Cutting batch work into shards: whole sequences, and frame ranges within a sequence with a warm-up.

The filtering backend (paper Sec. 3.4) is temporal: the filtered lines of frame ``i`` depend on the
frames before it. A shard that starts cold at frame ``a`` would therefore give different results near
``a`` than one long run. Each frame-range shard ``[start, stop)`` is therefore processed from
``warmup_start = max(0, start - warmup_frames)``: the pipeline is reset, frames ``warmup_start ..
start-1`` are run through it (outputs discarded), and only ``start .. stop-1`` are kept. See
``docs/scale.md`` for why the warm-up makes the results independent of the shard size.

The plan is a pure function of the sequence lengths and two integers, never of the executor or the
number of workers, so ``--executor local`` and ``--executor ray`` run exactly the same shards and
produce exactly the same numbers on any machine.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from linemark.errors import ConfigError

#: Output frames per shard. Big enough that the warm-up overhead stays small (~10 %), small enough
#: that a 5,000-frame sequence keeps 2-16 cores busy and a failed shard is cheap to redo.
DEFAULT_SHARD_FRAMES = 500
#: Frames run before a shard's first output frame to warm the temporal filter up.
DEFAULT_WARMUP_FRAMES = 50


@dataclass(frozen=True)
class FrameRange:
    """Output frames ``[start, stop)`` of the sequence at ``sequence``, run from ``warmup_start``.

    ``index`` is the shard's position in its sequence (0, 1, ...). Frames ``warmup_start .. start-1``
    only warm the filter up and are not part of this shard's output.
    """

    sequence: str
    start: int
    stop: int
    warmup_start: int
    index: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.warmup_start <= self.start < self.stop:
            raise ConfigError(f"shard of {self.sequence}: need 0 <= warmup_start <= start < stop, got "
                              f"{self.warmup_start}, {self.start}, {self.stop}")

    @property
    def name(self) -> str:
        """``<sequence folder name>[start:stop]``, the name failures are reported under."""
        return f"{Path(self.sequence).name}[{self.start}:{self.stop}]"

    @property
    def frames(self) -> int:
        """Output frames of this shard."""
        return self.stop - self.start

    @property
    def warmup_frames(self) -> int:
        return self.start - self.warmup_start

    @property
    def processed(self) -> range:
        """All frame indices this shard runs through the pipeline, warm-up included, in order."""
        return range(self.warmup_start, self.stop)

    def is_output(self, i: int) -> bool:
        return self.start <= i < self.stop


def split_frames(num_frames: int, shard_frames: int = DEFAULT_SHARD_FRAMES,
                 warmup_frames: int = DEFAULT_WARMUP_FRAMES) -> list[tuple[int, int, int]]:
    """``[(warmup_start, start, stop), ...]`` covering ``range(num_frames)`` exactly once.

    Shards are ``shard_frames`` long; a last piece shorter than half a shard is merged into the one
    before it (so no shard is mostly warm-up). ``num_frames == 0`` gives no shard.

    >>> split_frames(1200, 500, 50)
    [(0, 0, 500), (450, 500, 1200)]
    """
    if shard_frames < 1:
        raise ConfigError(f"--shard-frames must be >= 1, got {shard_frames}")
    if warmup_frames < 0:
        raise ConfigError(f"--warmup-frames must be >= 0, got {warmup_frames}")
    if num_frames < 0:
        raise ConfigError(f"num_frames must be >= 0, got {num_frames}")
    bounds = list(range(0, num_frames, shard_frames)) + [num_frames]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] < (shard_frames + 1) // 2:
        del bounds[-2]
    return [(max(0, a - warmup_frames), a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def plan_frame_shards(sequences: Iterable[tuple[str | os.PathLike, int]],
                      shard_frames: int = DEFAULT_SHARD_FRAMES,
                      warmup_frames: int = DEFAULT_WARMUP_FRAMES) -> list[FrameRange]:
    """Frame-range shards for ``(sequence path, num_frames)`` pairs, sequence by sequence, in order."""
    out: list[FrameRange] = []
    for path, n in sequences:
        for k, (w, a, b) in enumerate(split_frames(int(n), shard_frames, warmup_frames)):
            out.append(FrameRange(str(path), a, b, w, k))
    return out


def group_by_sequence(shards: Iterable[FrameRange]) -> dict[str, list[FrameRange]]:
    """Shards keyed by sequence path (insertion order kept), each list sorted by ``start``."""
    groups: dict[str, list[FrameRange]] = {}
    for s in shards:
        groups.setdefault(s.sequence, []).append(s)
    return {k: sorted(v, key=lambda s: s.start) for k, v in groups.items()}


def check_coverage(shards: list[FrameRange], num_frames: int) -> None:
    """Raise :class:`ConfigError` unless ``shards`` (one sequence) cover ``range(num_frames)`` exactly once."""
    pos = 0
    for s in sorted(shards, key=lambda s: s.start):
        if s.start != pos:
            raise ConfigError(f"{s.sequence}: shards leave a gap or overlap at frame {pos} (next starts at {s.start})")
        pos = s.stop
    if pos != num_frames:
        raise ConfigError(f"shards end at frame {pos}, the sequence has {num_frames}")

"""Which synthetic sequences a training run uses (torch-free): presets mixed, disjoint seeds per split.

Seeds: training sequence k of preset p uses ``data_seed + 100 * p + k`` (p: the preset's place in
:data:`ALL_PRESETS`); validation adds 50 (so the two
never meet for k < 50); the held-out test sets of the model card use ``TEST_SEED_BASE + 100 * p + k``,
far from any training seed; the calibration of the class weights (:mod:`linemark.net.calibration`) uses
``CALIB_SEED_BASE + 100 * p + k``, far from both.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from linemark.errors import SequenceError
from linemark.geometry.bev import BevSpec

PRESET_NAMES = ("default", "night", "occluded", "perpendicular", "worn")
"""The evaluated presets: a training run's default mix and the model card's test sets."""
EXTRA_PRESETS = ("yellow", "turns", "yellow_turns", "end_aisle", "yellow_end_aisle")
"""Presets a run may add to its mix (``linemark train --presets``) and that can be tested like the others.
They come after :data:`PRESET_NAMES`, so adding one changes no seed of the five."""
ALL_PRESETS = PRESET_NAMES + EXTRA_PRESETS
TEST_SEED_BASE = 900_000
CALIB_SEED_BASE = 980_000   # above the pipeline's held-out (950 000+) and tuning (970 000+) sequences


@dataclass(frozen=True)
class SeqSpec:
    """One sequence to generate: folder name, preset, seed and frame count."""

    name: str
    preset: str
    seed: int
    frames: int


@dataclass(frozen=True)
class DataPlan:
    """Training/validation data of one run. ``seqs_per_preset`` x ``frames`` per preset for training."""

    data_seed: int = 1000
    seqs_per_preset: int = 8
    frames: int = 50
    val_frames: int = 20
    presets: tuple[str, ...] = PRESET_NAMES

    def __post_init__(self) -> None:
        _check_presets(self.presets, "DataPlan")

    def train(self) -> list[SeqSpec]:
        return [SeqSpec(f"{p}_{self._seed(p, k)}", p, self._seed(p, k), self.frames)
                for p in self.presets for k in range(self.seqs_per_preset)]

    def val(self) -> list[SeqSpec]:
        return [SeqSpec(f"{p}_{self._seed(p, 50)}", p, self._seed(p, 50), self.val_frames) for p in self.presets]

    def _seed(self, preset: str, k: int) -> int:
        return self.data_seed + 100 * ALL_PRESETS.index(preset) + k


def test_plan(presets: tuple[str, ...] = PRESET_NAMES, seqs: int = 2, frames: int = 30) -> list[SeqSpec]:
    """Held-out test sequences (seeds never used for training or validation). A preset's seeds follow
    its place in :data:`PRESET_NAMES`, not in ``presets``: a subset tests on the same sequences as the
    whole set (``occluded`` alone is seeds 900 200+, not the 900 000+ of ``default``)."""
    return preset_plan(TEST_SEED_BASE, presets, seqs, frames, "test_plan")


def calib_plan(presets: tuple[str, ...] = PRESET_NAMES, seqs: int = 2, frames: int = 30) -> list[SeqSpec]:
    """The calibration sequences of the class weights: like :func:`test_plan` from :data:`CALIB_SEED_BASE`."""
    return preset_plan(CALIB_SEED_BASE, presets, seqs, frames, "calib_plan")


def preset_plan(base: int, presets: tuple[str, ...], seqs: int, frames: int, what: str = "plan") -> list[SeqSpec]:
    """``seqs`` sequences of ``frames`` per preset, seeds ``base + 100 * ALL_PRESETS.index(p) + k``."""
    _check_presets(presets, what)
    return [SeqSpec(f"{p}_{base + 100 * ALL_PRESETS.index(p) + k}", p, base + 100 * ALL_PRESETS.index(p) + k, frames)
            for p in presets for k in range(seqs)]


def _check_presets(presets: tuple[str, ...], what: str) -> None:
    """ValueError naming the unknown presets, or a list that is empty or names one twice (its sequences would
    be generated and counted twice)."""
    unknown = [p for p in presets if p not in ALL_PRESETS]
    if unknown:
        raise ValueError(f"{what}: unknown preset(s) {', '.join(unknown)} (known: {', '.join(ALL_PRESETS)})")
    if not presets or len(set(presets)) != len(presets):
        raise ValueError(f"{what}: the presets {', '.join(presets) or '(none)'} must be distinct and at least one")


RENDER_SIZE = (640, 480)   # (W, H) of the rendered views of sessions 1-15's data; the paper's are 1280x960


def sized_root(base: str | Path, render_size: tuple[int, int]) -> Path:
    """``base`` for views of :data:`RENDER_SIZE`, ``base-WxH`` for any other size: one folder per size, since
    :func:`ensure_sequences` refuses a sequence rendered at another size than asked."""
    if tuple(render_size) == RENDER_SIZE:
        return Path(base)
    return Path(f"{base}-{render_size[0]}x{render_size[1]}")


def network_bev_spec(bev_size: tuple[int, int]) -> BevSpec:
    """The default BEV extent (18 m x 14.4 m) at the network's BEV size (H, W)."""
    return BevSpec().scaled_to(*bev_size)


def _finished_size(path: Path, frames: int) -> tuple[int, int] | None:
    """The view size (W, H) of the finished sequence of ``frames`` frames at ``path`` (its ``sequence.json``)
    whose images, masks and boxes are this generator version's, else None (network training reads nothing
    else: a version that changed only the line labels, see ``IMAGE_COMPATIBLE_VERSIONS``, is kept)."""
    from linemark.data.synth import IMAGE_COMPATIBLE_VERSIONS

    try:
        d = json.loads(path.read_text())
        size = tuple(int(x) for x in d.get("image_size", []))
    except (OSError, ValueError, TypeError, AttributeError):
        return None
    finished = (bool(d.get("complete", True)) and d.get("num_frames") == frames
                and (d.get("meta") or {}).get("generator_version") in IMAGE_COMPATIBLE_VERSIONS)
    return size if finished and len(size) == 2 else None


def _complete(path: Path, frames: int, image_size: tuple[int, int]) -> bool:
    """:func:`_finished_size` is ``image_size``: the sequence can be reused as it is."""
    return _finished_size(path, frames) == tuple(image_size)


def ensure_sequences(specs: list[SeqSpec], root: Path, image_size: tuple[int, int] = RENDER_SIZE,
                     bev_spec: BevSpec | None = None, progress: bool = True) -> list[Path]:
    """Generate the sequences of ``specs`` under ``root`` unless already complete; returns their folders.

    Sequences are rendered like the ones the pipeline runs on (``image_size`` views, the default
    600x480 BevSpec at 3 cm/px); the network cache resizes them (:mod:`linemark.net.cache`)."""
    from linemark.data.synth import generate_sequence  # the data module (written in parallel)

    out = []
    for s in specs:
        d = root / s.name
        size = _finished_size(d / "sequence.json", s.frames)
        # a finished sequence of another size is the caller's mistake, not stale data: refused, kept
        if size is not None and size != tuple(image_size):
            raise SequenceError(f"{d / 'sequence.json'}: field 'image_size' is {size[0]}x{size[1]}, but "
                                f"{image_size[0]}x{image_size[1]} views were asked for: keep one root per render "
                                "size (nothing was regenerated)")
        if size is None:
            generate_sequence(d, frames=s.frames, seed=s.seed, preset=s.preset, image_size=tuple(image_size),
                              bev_spec=bev_spec or BevSpec(), force=True, progress=progress)
        out.append(d)
    return out

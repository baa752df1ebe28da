"""``generate_sequence``: render a synthetic parking-lot sequence into the LineMark sequence format.

Same (frames, seed, preset, image size, BEV spec) -> the same bytes on disk. The sequence's
``meta`` records all of them (plus the preset's full configuration) so that a folder can be
recognised as "the same sequence" and reused (see :mod:`linemark.data.demo`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from dataclasses import dataclass
from pathlib import Path

from linemark.data.frame_io import encode_frame
from linemark.data.presets import get_preset
from linemark.data.scene import SyntheticScene
from linemark.data.sequence_writer import SequenceWriter, bev_spec_to_dict, folder_state
from linemark.errors import ConfigError
from linemark.geometry.bev import BevSpec
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.source_hash import source_hash

GENERATOR_VERSION = 4  # 2: vehicles_2d carry contact_uv; 3: boundary lines by the shared key-point rule;
# 4: that rule on each car's contact point (cars across the ego's path count on their key point's side)
# versions whose images, masks and boxes are the same as this one's (only line labels differ)
IMAGE_COMPATIBLE_VERSIONS = (2, 3, 4)


@dataclass(frozen=True)
class GenerateSummary:
    """What :func:`generate_sequence_with_summary` did: counts and seconds."""

    path: Path
    frames: int
    build_s: float
    render_s: float
    write_s: float
    lines: int
    boxes: int
    cpu_s: float = float("nan")  # CPU seconds of rendering + writing (all processes), build excluded

    @property
    def fps(self) -> float:
        return self.frames / max(self.render_s + self.write_s, 1e-9)

    @property
    def cpu_ms_per_frame(self) -> float:
        return 1000.0 * self.cpu_s / max(self.frames, 1)


def _check_args(frames: int, seed: int, image_size) -> tuple[int, int]:
    if not isinstance(frames, int) or isinstance(frames, bool) or frames <= 0:
        raise ConfigError(f"generate: field 'frames' must be a positive integer, got {frames!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"generate: field 'seed' must be an integer >= 0, got {seed!r}")
    try:
        w, h = (int(image_size[0]), int(image_size[1]))
    except (TypeError, ValueError, IndexError):
        raise ConfigError(f"generate: field 'image_size' must be (width, height), got {image_size!r}") from None
    if not (64 <= w <= 1280 and 48 <= h <= 960):
        raise ConfigError(f"generate: field 'image_size' must be between 64x48 and 1280x960, got {w}x{h}")
    return w, h


GENERATOR_ROOTS = ("linemark.data.scene", "linemark.data.frame_io", "linemark.geometry.synthetic_rig")
"""The modules that decide a synthetic sequence's bytes: the scene (world, trajectory, renderer, ground truth),
the frame files' encoding and the rig. :func:`generator_code_hash` covers them and every module of the package
they import (the camera models, the BEV, the landmark types), and nothing else: the reader, the writer's folder
checks, the plans and this module's orchestration change no byte of a frame."""


def generator_code_hash() -> str:
    """Short hash of the generator's source (:data:`GENERATOR_ROOTS` and their import closure,
    :func:`~linemark.source_hash.source_hash`): a cached sequence made by other code is a different sequence
    (its bytes would differ)."""
    return source_hash(GENERATOR_ROOTS)


def sequence_meta(frames: int, seed: int, preset: str, image_size, bev_spec: BevSpec) -> dict:
    cfg = get_preset(preset)
    return {"generator": "linemark.synth", "generator_version": GENERATOR_VERSION,
            "generator_code": generator_code_hash(), "preset": preset, "seed": seed,
            "frames": frames, "image_size": list(image_size), "bev_spec": bev_spec_to_dict(bev_spec),
            "fps": cfg.fps, "config": cfg.to_dict()}


_SCENE: SyntheticScene | None = None  # the scene inherited by forked render workers
_ENCODE: dict = {}                    # and the writer's encoding settings


def _render_one(i: int):
    return _render_encode(_SCENE, i, _ENCODE)  # type: ignore[arg-type]


def _render_encode(scene: SyntheticScene, i: int, enc_args: dict):
    """Render frame ``i`` and encode its files (done in the workers: only bytes travel back)."""
    f = scene.render(i)
    enc = encode_frame(f.images, f.gt, **enc_args)
    return f.timestamp_s, f.T_world_ego, enc, len(f.gt.lines), len(f.gt.vehicles_2d)


def _frames(scene: SyntheticScene, frames: int, workers: int, enc_args: dict):
    """Yield (timestamp, pose, EncodedFrame, #lines, #boxes) in order, from ``workers`` forked processes."""
    global _SCENE, _ENCODE
    if workers <= 1 or frames < 4 or "fork" not in mp.get_all_start_methods():
        for i in range(frames):
            yield _render_encode(scene, i, enc_args)
        return
    _SCENE, _ENCODE = scene, enc_args
    try:
        with mp.get_context("fork").Pool(workers) as pool:
            yield from pool.imap(_render_one, range(frames), chunksize=1)
    finally:
        _SCENE, _ENCODE = None, {}


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children."""
    import resource

    r, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime + c.ru_utime + c.ru_stime


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def generate_sequence_with_summary(out_dir: str | os.PathLike, frames: int, seed: int, preset: str = "default",
                                   image_size=(1280, 960), bev_spec: BevSpec | None = None, force: bool = False,
                                   progress: bool = True, workers: int | None = None) -> GenerateSummary:
    """Like :func:`generate_sequence` and returns a :class:`GenerateSummary`. ``workers`` render
    processes (default :func:`default_workers`); the output does not depend on it."""
    cfg = get_preset(preset)  # ConfigError for an unknown preset before touching the disk
    size = _check_args(frames, seed, image_size)
    spec = bev_spec if bev_spec is not None else BevSpec()
    meta = sequence_meta(frames, seed, preset, size, spec)
    t0 = time.perf_counter()
    # the writer first: a folder holding another sequence is refused before any work
    writer = SequenceWriter(out_dir, synthetic_rig(size), spec, meta, force=force, name=f"synth-{preset}-{seed}")
    scene = SyntheticScene(cfg, seed, frames, size, spec)
    build_s = time.perf_counter() - t0
    n_lines = n_boxes = 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=frames, desc=f"generate {preset} seed {seed} {size[0]}x{size[1]}", unit="frame")
    t1 = time.perf_counter()
    c1 = _cpu_s()
    write_s = 0.0
    enc_args = {"image_size": size, "mask_shape": spec.shape, "image_ext": writer.image_ext,
                "jpeg_quality": writer.jpeg_quality, "with_gt": True, "where": str(out_dir)}
    with writer:
        for ts, T, enc, n_l, n_b in _frames(scene, frames, workers or default_workers(), enc_args):
            t2 = time.perf_counter()
            writer.write_encoded(enc, ts, T)
            write_s += time.perf_counter() - t2
            n_lines += n_l
            n_boxes += n_b
            if bar is not None:
                bar.update(1)
    render_s = time.perf_counter() - t1 - write_s
    cpu_s = _cpu_s() - c1
    if bar is not None:
        bar.close()
    return GenerateSummary(Path(out_dir), frames, build_s, render_s, write_s, n_lines, n_boxes, cpu_s)


def sequence_state(out_dir: str | os.PathLike, frames: int, seed: int, preset: str = "default",
                   image_size=(1280, 960), bev_spec: BevSpec | None = None) -> str:
    """What ``out_dir`` holds against what :func:`generate_sequence` with these arguments would write
    (:func:`~linemark.data.sequence_writer.folder_state`): ``"complete"`` is exactly that sequence, finished (the
    same preset, seed, frames, sizes and generator code: rendering it again is not needed); ``"other"`` needs
    ``force`` (another sequence, or one the generator's code of another version rendered)."""
    size = _check_args(frames, seed, image_size)
    spec = bev_spec if bev_spec is not None else BevSpec()
    return folder_state(out_dir, sequence_meta(frames, seed, preset, size, spec), size, spec, frames)


def generate_sequence(out_dir: str | os.PathLike, frames: int, seed: int, preset: str = "default",
                      image_size=(1280, 960), bev_spec: BevSpec | None = None, force: bool = False,
                      progress: bool = True, workers: int | None = None) -> Path:
    """Render ``frames`` frames of preset ``preset`` (seeded) into the sequence folder ``out_dir``.

    ``image_size`` (width, height) is the size of every camera image (4:3, up to 1280x960; the
    network trains on 256x192 directly); the GT masks are rendered at ``bev_spec`` (default
    ``BevSpec()``). Refuses a folder holding a different sequence unless ``force``. Returns the path.
    """
    return generate_sequence_with_summary(out_dir, frames, seed, preset, image_size, bev_spec, force, progress,
                                          workers).path

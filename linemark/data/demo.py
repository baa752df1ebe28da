"""The built-in demo sequence: generated once into the cache, then reused.

``linemark demo`` and the studio's default call :func:`demo_sequence`; a new user sees a sequence
with no data of their own. The cache folder is ``linemark.paths.cache_dir() / "demo" / <key>``;
a cached sequence is reused only when it is complete and was made with the same parameters and
generator version (else it is regenerated in place).
"""

from __future__ import annotations

import json
from pathlib import Path

from linemark.data.sequence_writer import SEQUENCE_FORMAT
from linemark.data.synth import generate_sequence, sequence_meta
from linemark.geometry.bev import BevSpec
from linemark.paths import cache_dir

DEMO_FRAMES = 60
DEMO_SEED = 7
DEMO_PRESET = "default"
DEMO_SIZE = (640, 480)


def demo_path(frames: int = DEMO_FRAMES, seed: int = DEMO_SEED, preset: str = DEMO_PRESET,
              image_size: tuple[int, int] = DEMO_SIZE) -> Path:
    return cache_dir() / "demo" / f"{preset}-s{seed}-n{frames}-{image_size[0]}x{image_size[1]}"


def is_cached(path: Path, meta: dict) -> bool:
    """True when ``path`` holds a complete sequence generated with exactly ``meta``."""
    try:
        d = json.loads((path / "sequence.json").read_text())
    except (OSError, ValueError):
        return False
    return (d.get("format") == SEQUENCE_FORMAT and d.get("complete") is True
            and d.get("num_frames") == meta["frames"] and d.get("meta") == json.loads(json.dumps(meta)))


def demo_sequence(frames: int = DEMO_FRAMES, seed: int = DEMO_SEED, preset: str = DEMO_PRESET,
                  image_size: tuple[int, int] = DEMO_SIZE, progress: bool = True,
                  regenerate: bool = False) -> tuple[Path, bool]:
    """The demo sequence folder, generating it if needed. Returns (path, generated_now)."""
    path = demo_path(frames, seed, preset, image_size)
    spec = BevSpec()
    if not regenerate and is_cached(path, sequence_meta(frames, seed, preset, image_size, spec)):
        return path, False
    generate_sequence(path, frames, seed, preset, image_size, spec, force=True, progress=progress)
    return path, True

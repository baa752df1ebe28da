"""``linemark demo``: make (once) or reuse the cached demo sequence and print where it is.

    linemark demo [--regenerate] [--preview PNG]
"""

from __future__ import annotations

import argparse

import cv2

from linemark.data.demo import DEMO_FRAMES, DEMO_PRESET, DEMO_SEED, DEMO_SIZE, demo_sequence
from linemark.data.scene import preview_grid
from linemark.data.sequence import Sequence
from linemark.fileio import atomic_write_bytes


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "demo", help="make or reuse the built-in demo sequence",
        description=f"Generate the built-in demo sequence ({DEMO_FRAMES} frames, preset '{DEMO_PRESET}', seed "
        f"{DEMO_SEED}, {DEMO_SIZE[0]}x{DEMO_SIZE[1]}) into the cache (LINEMARK_CACHE or ~/.cache/linemark), "
        "or reuse it, and print its path. The studio opens it by default.",
    )
    p.add_argument("--regenerate", action="store_true", help="render it again even if cached")
    p.add_argument("--preview", metavar="PNG", help="also write a 2x2 mosaic of the first frame")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    path, made = demo_sequence(progress=not args.quiet, regenerate=args.regenerate)
    seq = Sequence.open(path)
    print(f"{'generated' if made else 'reusing'} demo sequence: {path}")
    print(f"  {len(seq)} frames, {seq.image_size[0]}x{seq.image_size[1]} per camera, ground truth: {seq.has_ground_truth}")
    for line in seq.report:
        print(f"  problem: {line}")
    if args.preview:
        grid = preview_grid(seq.images(0), 1280)
        ok, buf = cv2.imencode(".png", cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
        atomic_write_bytes(args.preview, buf.tobytes())
        print(f"  preview: {args.preview}")
    return 0

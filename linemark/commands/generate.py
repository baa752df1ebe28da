"""``linemark generate``: render a synthetic parking-lot sequence.

    linemark generate OUT --frames N --seed S --preset P [--size WxH] [--bev HxW] [--force]
"""

from __future__ import annotations

import argparse

from linemark.data.presets import PRESETS
from linemark.data.synth import generate_sequence_with_summary
from linemark.errors import ConfigError
from linemark.geometry.bev import BevSpec


def parse_size(text: str, what: str = "--size") -> tuple[int, int]:
    """'WxH' -> (W, H); ConfigError naming the option otherwise."""
    try:
        a, b = text.lower().split("x")
        return int(a), int(b)
    except ValueError:
        raise ConfigError(f"{what}: expected WIDTHxHEIGHT such as 1280x960, got {text!r}") from None


def add_parser(subparsers) -> argparse.ArgumentParser:
    presets = "; ".join(f"{k}: {v.description}" for k, v in PRESETS.items())
    p = subparsers.add_parser(
        "generate", help="render a synthetic parking-lot sequence with ground truth",
        description="Render a seeded synthetic parking-lot sequence (4 fisheye views through the built-in rig, "
        "odometry, landmark polylines, BEV masks, vehicle boxes) into a LineMark sequence folder. "
        f"Presets -- {presets}.",
        epilog="Same seed, preset and sizes give the same bytes. Example: linemark generate /tmp/seq --frames 100 "
        "--seed 1 --preset night --size 256x192 --bev 240x192",
    )
    p.add_argument("out", metavar="OUT", help="output sequence folder (created; refused if it holds another sequence)")
    p.add_argument("--frames", type=int, default=100, help="number of frames (default 100, at 10 frames/s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--preset", default="default", help=f"one of {', '.join(PRESETS)} (default: default)")
    p.add_argument("--size", default="1280x960", help="camera image size WxH (default 1280x960, as in the paper)")
    p.add_argument("--bev", default=None, metavar="HxW",
                   help="GT mask size HxW over the default 18 m x 14.4 m BEV (default 600x480, e.g. 240x192)")
    p.add_argument("--workers", type=int, default=None, help="render processes (default: up to 2)")
    p.add_argument("--force", action="store_true", help="overwrite an output folder holding a different sequence")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--count", type=int, default=1, metavar="K",
                   help="render K sequences, seeds SEED..SEED+K-1, into OUT/<preset>_s<seed> (default 1: OUT itself)")
    from linemark.scale.cli import add_executor_args
    add_executor_args(p, workers=False, shards=False)
    return p


def run(args: argparse.Namespace) -> int:
    size = parse_size(args.size)
    spec = BevSpec()
    if args.bev:
        bh, bw = parse_size(args.bev, "--bev")
        if bh <= 0 or bw <= 0:
            raise ConfigError(f"--bev: size must be positive, got {args.bev!r}")
        spec = spec.scaled_to(bh, bw)
    if args.count != 1 or args.executor not in (None, "serial"):  # one shard per sequence (docs/scale.md)
        from linemark.scale.cli import generate_command
        return generate_command(args, size, spec)
    s = generate_sequence_with_summary(args.out, args.frames, args.seed, args.preset, size, spec, force=args.force,
                                       progress=not args.quiet, workers=args.workers)
    print(f"wrote {s.frames} frames to {s.path}  ({size[0]}x{size[1]} x 4 cameras, BEV mask "
          f"{spec.width_px}x{spec.height_px} at {spec.m_per_px:.3f} m/px)")
    print(f"  world built in {s.build_s:.1f} s; rendered+written at {s.fps:.1f} frames/s")
    print(f"  ground truth: {s.lines} landmark polylines, {s.boxes} vehicle boxes")
    return 0

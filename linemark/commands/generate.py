"""``linemark generate``: render a synthetic parking-lot sequence, or every sequence of a plan.

    linemark generate OUT --frames N --seed S --preset P [--size WxH] [--bev HxW] [--force]
    linemark generate --plan heldout OUT_ROOT [--dry-run] [--force]
"""

from __future__ import annotations

import argparse

from linemark.data.presets import PRESETS
from linemark.data.synth import generate_sequence_with_summary
from linemark.errors import ConfigError
from linemark.geometry.bev import BevSpec

# the options a plan fixes for each of its sequences (None: not given on the command line)
_SEQUENCE_OPTIONS = {"frames": 100, "seed": 0, "preset": "default", "size": "1280x960", "count": 1}


def parse_size(text: str, what: str = "--size") -> tuple[int, int]:
    """'WxH' -> (W, H); ConfigError naming the option otherwise."""
    try:
        a, b = text.lower().split("x")
        return int(a), int(b)
    except ValueError:
        raise ConfigError(f"{what}: expected WIDTHxHEIGHT such as 1280x960, got {text!r}") from None


def add_parser(subparsers) -> argparse.ArgumentParser:
    from linemark.scale.plan import builtin_plans

    presets = "; ".join(f"{k}: {v.description}" for k, v in PRESETS.items())
    plans = ", ".join(builtin_plans())
    p = subparsers.add_parser(
        "generate", help="render a synthetic parking-lot sequence with ground truth",
        description="Render a seeded synthetic parking-lot sequence (4 fisheye views through the built-in rig, "
        "odometry, landmark polylines, BEV masks, vehicle boxes) into a LineMark sequence folder. "
        f"Presets -- {presets}.",
        epilog="Same seed, preset and sizes give the same bytes. Examples: linemark generate /tmp/seq --frames 100 "
        "--seed 1 --preset night --size 256x192 --bev 240x192; linemark generate --plan heldout runs/heldout1280 "
        "(the held-out sequences of docs/evaluation.md, each into runs/heldout1280/<name>).",
    )
    p.add_argument("out", metavar="OUT", help="output sequence folder (created; refused if it holds another sequence); "
                   "with --plan the folder the plan's sequences go into")
    p.add_argument("--frames", type=int, default=None, help="number of frames (default 100, at 10 frames/s)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)} (default: default)")
    p.add_argument("--size", default=None, help="camera image size WxH (default 1280x960, as in the paper)")
    p.add_argument("--bev", default=None, metavar="HxW",
                   help="GT mask size HxW over the default 18 m x 14.4 m BEV (default 600x480, e.g. 240x192)")
    p.add_argument("--workers", type=int, default=None, help="render processes (default: up to 2)")
    p.add_argument("--force", action="store_true", help="overwrite an output folder holding a different sequence")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--count", type=int, default=None, metavar="K",
                   help="render K sequences, seeds SEED..SEED+K-1, into OUT/<preset>_s<seed> (default 1: OUT itself)")
    p.add_argument("--plan", metavar="NAME|FILE", default=None,
                   help=f"render every sequence of a plan (a TOML file, or a built-in one: {plans}) into OUT/<name>, "
                   "skipping those already there, complete and current; the plan gives each sequence's preset, "
                   "seed, frames and sizes (format: linemark/scale/plan.py)")
    p.add_argument("--dry-run", action="store_true",
                   help="with --plan: list which sequences are up to date and which would be rendered, render none")
    from linemark.scale.cli import add_executor_args
    add_executor_args(p, workers=False, shards=False)
    return p


def run(args: argparse.Namespace) -> int:
    if args.plan is not None:
        return _run_plan(args)
    if args.dry_run:
        raise ConfigError("--dry-run: only with --plan")
    for key, default in _SEQUENCE_OPTIONS.items():
        if getattr(args, key) is None:
            setattr(args, key, default)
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


def _run_plan(args: argparse.Namespace) -> int:
    """``linemark generate --plan``: the plan's sequences into ``OUT/<name>``, the current ones skipped."""
    from linemark.scale.batch import generate_plan, plan_jobs
    from linemark.scale.plan import load_plan

    given = [k for k in (*_SEQUENCE_OPTIONS, "bev") if getattr(args, k) is not None]
    if given:
        raise ConfigError(f"--plan: the plan sets each sequence's preset, seed, frames and sizes; "
                          f"drop --{given[0]}")
    plan = load_plan(args.plan)
    if args.dry_run:
        todo, done = plan_jobs(plan, args.out)
        for folder in done:
            print(f"up to date   {folder}")
        for job, state in todo:
            what = {"absent": "to render", "incomplete": "unfinished"}.get(state, "differs")
            why = "  holds another sequence or another generator version's: --force replaces it" if state == "other" else ""
            (w, h), seq = job.image_size, f"{job.preset}, seed {job.seed}, {job.frames} frames"
            print(f"{what:12s} {job.folder}  ({seq}, {w}x{h}){why}")
        print(f"{plan.source}: {len(done)} of {len(plan.sequences)} sequence(s) up to date, {len(todo)} to render")
        return 0
    from linemark.scale.cli import _fail_if_shards_failed, _report_problems, executor_from_args

    args.pool_workers = None  # generate's own --workers means render processes per sequence
    with executor_from_args(args) as ex:
        res, summaries, done = generate_plan(plan, args.out, executor=ex, force=args.force, progress=not args.quiet)
    for folder in done:
        print(f"up to date: {folder}")
    for s in summaries:
        print(f"wrote {s.frames} frames to {s.path}  (world built in {s.build_s:.1f} s; "
              f"{s.lines} polylines, {s.boxes} vehicle boxes)")
    print(f"{plan.source}: {len(done)} sequence(s) up to date, {len(summaries)} rendered"
          + (f" on {ex.name} in {res.wall_s:.1f} s" if summaries else ""))
    _report_problems(res)
    _fail_if_shards_failed(res)
    return 0

"""``linemark train``: train LineMarkNet on synthetic sequences (generated if absent); resumable.

The command that made a model is in its sidecar (``training.command``, written by ``linemark export`` from
the checkpoint's options with :func:`command_for`) and in ``docs/model_card.md``.

Torch is imported inside :func:`run` so that ``import linemark.cli`` stays torch-free.
"""

from __future__ import annotations

import argparse

from linemark.errors import ConfigError
from linemark.net.data_plan import PRESET_NAMES


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "train", help="train LineMarkNet on synthetic data (needs the 'train' extra: torch)",
        description="Train LineMarkNet (paper §3.2) on synthetic sequences of all presets. Generates the data "
                    "into OUT/data if absent, caches the stitched BEVs, trains for a wall-clock budget with "
                    "validation and a checkpoint (OUT/ckpt/) per epoch. Re-running the same command resumes.",
        epilog="example: linemark train --config small --out runs/small --minutes 45 --data-seed 1000")
    p.add_argument("--config", default="small", help="registry config: nano, small, paper (default small)")
    p.add_argument("--out", default="runs/small", help="run folder (data, checkpoints, log.jsonl)")
    p.add_argument("--minutes", type=float, default=45.0, help="wall-clock cap of the optimisation (default 45)")
    p.add_argument("--steps", type=int, default=0,
                   help="optimisation steps; the LR schedule runs over them (reproducible). 0: over --minutes")
    p.add_argument("--data-seed", type=int, default=1000, help="base seed of the training sequences (default 1000)")
    p.add_argument("--tasks", default="seg,det", help="heads to train: seg, det or seg,det (ablation)")
    p.add_argument("--batch", type=int, default=2, help="frames per step (default 2)")
    p.add_argument("--lr", type=float, default=2e-3, help="peak AdamW learning rate (cosine over the budget)")
    p.add_argument("--presets", default=",".join(PRESET_NAMES), metavar="P1,P2,...",
                   help="presets of the training mix, --seqs-per-preset sequences each (default: the five evaluated "
                        "ones; 'yellow' adds lots with yellow slot lines and more angled rows). A preset's seeds "
                        "do not depend on which others are in the mix")
    p.add_argument("--seqs-per-preset", type=int, default=8, help="training sequences per preset (default 8)")
    p.add_argument("--frames", type=int, default=50, help="frames per training sequence (default 50)")
    p.add_argument("--data-root", default=None, help="share generated data between runs (default OUT/data)")
    p.add_argument("--render-size", default="640x480", metavar="WxH",
                   help="camera image size the training sequences are rendered at (default 640x480, the runs up to "
                        "session 15; 1280x960 is the paper's and linemark generate's). The network's inputs keep "
                        "their size: the BEV is stitched from the rendered views and resized, as at inference")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument("--channels-last", action="store_true",
                   help="NHWC memory order for weights and inputs: same model, about 14%% less time per step on "
                        "this CPU (session 8); off by default so the documented runs stay as they were")
    p.add_argument("--contact-weight", type=float, default=0.2,
                   help="weight of the ground-contact key point's L1 loss (default 0.2; the shipped model used 0.5, "
                        "see docs/model_card.md; the key points place the stationary-vehicle boundary line)")
    p.add_argument("--contact-heatmap", action="store_true",
                   help="add the contact key point heatmap and its offset (CenterNet's pose variant): each box's "
                        "regressed key point snaps to the nearest heatmap peak inside the box (docs/network.md)")
    p.add_argument("--contact-own-conv", action="store_true",
                   help="the contact heatmap (implies --contact-heatmap) on a 3x3 conv of its own instead of the "
                        "detection head's shared one")
    p.add_argument("--contact-detach", action="store_true",
                   help="the contact heatmap on its own conv (implies --contact-own-conv) behind a stop-gradient: "
                        "it learns from the shared features without changing them, so boxes and lines train as "
                        "without it")
    p.add_argument("--seg-loss", choices=("dice", "lovasz"), default="dice",
                   help="the segmentation's region term beside the cross-entropy: soft dice over the line classes "
                        "(default; the shipped model's) or the Lovász-softmax surrogate of their IoU")
    p.add_argument("--class-weights", default="0.5,2,2,2", metavar="W0,W1,W2,W3",
                   help="cross-entropy weights of background, parking, lane, median (default 0.5,2,2,2)")
    p.add_argument("--box-iou-weight", type=float, default=0.0, metavar="W",
                   help="weight of a GIoU loss on the vehicle boxes decoded at their centre cells, beside "
                        "CenterNet's L1s (default 0: the shipped recipe; the AP is scored at IoU 0.7)")
    p.add_argument("--init", default=None, metavar="CKPT|ONNX",
                   help="start from this checkpoint's model weights (a fine-tune of, e.g., runs/small21/ckpt/best.pt), "
                        "or from a shipped ONNX file's (linemark/models/small.onnx, read back by "
                        "linemark.net.onnx_import; its batch norms are folded, so they stay frozen); the optimiser and "
                        "the schedule start afresh, and the graph must be the run's")
    p.add_argument("--freeze-bn", action="store_true",
                   help="keep every batch norm in eval mode while training (its statistics fixed; implied by an "
                        "--init whose batch norms were folded by the export)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the weights' initialisation, the batch order and the augmentation (default 0, "
                        "the shipped model's); the data set is --data-seed's. Two seeds of one recipe measure "
                        "the run-to-run spread")
    p.add_argument("--export", default=None, metavar="FILE.onnx",
                   help="when the run ends, export its best checkpoint (ckpt/best.pt; final.pt without a validation) "
                        "to this ONNX file and its sidecar, as linemark export does")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def parse_class_weights(text: str) -> tuple[float, ...]:
    """``"0.5,2,2,2"`` -> ``(0.5, 2.0, 2.0, 2.0)``; four positive numbers or a ConfigError naming the field."""
    try:
        w = tuple(float(t) for t in text.split(","))
    except ValueError:
        w = ()
    if len(w) != 4 or not all(x > 0 for x in w):
        raise ConfigError(f"--class-weights: field 'class_weights' is {text!r}, expected four positive numbers "
                          "(background, parking, lane, median), e.g. 0.5,2,2,2")
    return w


#: TrainOptions fields whose command-line flag takes another form than ``--field-name VALUE``
def _joined(v) -> str:
    return ",".join(v) if isinstance(v, (list, tuple)) else str(v)


_FLAG_VALUE = {"presets": _joined, "tasks": _joined,
               "render_size": lambda v: v if isinstance(v, str) else "x".join(str(int(x)) for x in v),
               "class_weights": lambda v: ",".join(f"{float(x):g}" for x in (v.split(",") if isinstance(v, str) else v))}
#: options named in the command even at their default: what the run is (model, folder, budget, data)
_ALWAYS = ("config", "out", "minutes", "data_seed")


def _text(dest: str, v) -> str:
    if dest in _FLAG_VALUE:
        return _FLAG_VALUE[dest](v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def command_for(options: dict) -> str:
    """The ``linemark train`` command that reproduces a run's ``TrainOptions`` (``asdict``, as checkpoints
    store them): config, out, minutes and data seed, then every option with a flag whose value differs
    from the flag's default, in the parser's order. Options without a flag (``weight_decay``, ``log_every``, ...) cannot be given on the command line;
    when one differs from ``TrainOptions``' default, the command ends with a ``# not reproducible`` note."""
    import shlex
    from dataclasses import fields

    sub = argparse.ArgumentParser().add_subparsers()
    parser = add_parser(sub)
    parts, flagged = ["linemark", "train"], set()
    for act in parser._actions:
        if not act.option_strings or act.dest in ("help", "no_progress", "export"):
            continue
        flagged.add(act.dest)
        if act.dest not in options:
            continue
        v = options[act.dest]
        if isinstance(act, argparse._StoreTrueAction):
            if v:
                parts.append(act.option_strings[0])
            continue
        text = _text(act.dest, v)
        default = None if act.default is None else _text(act.dest, act.type(act.default) if act.type else act.default)
        if act.dest not in _ALWAYS and (text == default or (act.default is None and v is None)):
            continue
        parts += [act.option_strings[0], shlex.quote(text)]
    cmd = " ".join(parts)
    try:  # the defaults of the options without a flag (TrainOptions needs torch only at train time)
        from linemark.net.train import TrainOptions

        extra = [f.name for f in fields(TrainOptions) if f.name not in flagged and f.name in options
                 and options[f.name] != f.default]   # (all flagless options are scalars)
    except ImportError:
        extra = []
    verb = "differs from its default" if len(extra) == 1 else "differ from their defaults"
    return cmd + (f"  # not reproducible: {', '.join(extra)} {verb}" if extra else "")


def run(args: argparse.Namespace) -> int:
    import os

    # Busy-waiting OpenMP threads thrash on a shared 2-core machine (5-10x slower steps); must be set
    # before torch loads its OpenMP runtime.
    tasks = tuple(t.strip() for t in args.tasks.split(",") if t.strip())
    if not tasks or any(t not in ("seg", "det") for t in tasks):
        raise ConfigError(f"--tasks: field 'tasks' is {args.tasks!r}, expected seg, det or seg,det")
    from linemark.net.data_plan import DataPlan
    from linemark.net.registry import get_config

    presets = tuple(t.strip() for t in args.presets.split(",") if t.strip())
    try:
        DataPlan(presets=presets)       # the one check of the names, before torch loads
    except ValueError as exc:
        raise ConfigError(f"--presets: field 'presets' is {args.presets!r}: {exc}") from None
    get_config(args.config)  # unknown names fail before torch loads
    class_weights = parse_class_weights(args.class_weights)
    from linemark.commands.generate import parse_size

    render_size = parse_size(args.render_size, "--render-size")
    if not args.box_iou_weight >= 0:
        raise ConfigError(f"--box-iou-weight: field 'box_iou_weight' is {args.box_iou_weight}, expected a number >= 0")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from linemark.net.train import TrainOptions, train
    opts = TrainOptions(config=args.config, out=args.out, minutes=args.minutes, steps=args.steps, data_seed=args.data_seed,
                        batch=args.batch, lr=args.lr, tasks=tasks, presets=presets,
                        seqs_per_preset=args.seqs_per_preset,
                        frames=args.frames, threads=args.threads, data_root=args.data_root, render_size=render_size,
                        channels_last=args.channels_last, contact_weight=args.contact_weight,
                        contact_heatmap=args.contact_heatmap, contact_own_conv=args.contact_own_conv,
                        contact_detach=args.contact_detach, seg_loss=args.seg_loss, class_weights=class_weights,
                        box_iou_weight=args.box_iou_weight, seed=args.seed, init=args.init,
                        freeze_bn=args.freeze_bn)
    if args.export and not str(args.export).endswith(".onnx"):
        raise ConfigError(f"--export: field 'export' is {args.export!r}, expected a path ending in .onnx")
    metrics = train(opts, progress=not args.no_progress)
    print(" ".join(f"{k}={v:.4f}" for k, v in metrics.items()))
    if not args.export:
        return 0
    from pathlib import Path

    from linemark.commands import export

    ckpt = Path(opts.out) / "ckpt"
    best = ckpt / "best.pt" if (ckpt / "best.pt").is_file() else ckpt / "final.pt"
    parser = export.add_parser(argparse.ArgumentParser().add_subparsers())      # (its defaults: the parity tolerance)
    return export.run(parser.parse_args([str(best), "--out", str(args.export)]))

"""``linemark calibrate``: fit the class weights of a model's segmentation argmax on calibration seeds.

Generates (once) the calibration sequences of :func:`linemark.net.data_plan.calib_plan` under ``--root``,
runs the model on them with onnxruntime, fits the weights (:mod:`linemark.net.calibration`) and writes them
into the model's sidecar, where the runtime picks them up. Torch-free.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from linemark.errors import ConfigError


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("calibrate", help="fit a model's per-class argmax weights on calibration seeds",
                       description="Fit the weights of the segmentation classes before the argmax (labels = "
                                   "argmax_c w_c p_c, background 1) to maximise the mean line IoU on synthetic "
                                   "sequences of seeds 980 000+ (never trained, validated or tested on), and "
                                   "write them into the model's sidecar JSON. The probabilities are unchanged.",
                       epilog="example: linemark calibrate --model linemark/models/small.onnx --root runs/calib")
    p.add_argument("--model", default=None, help="ONNX model (default: the shipped small); its sidecar is updated")
    p.add_argument("--root", default=None,
                   help="where the calibration sequences and caches live (default runs/calib, or runs/calib-WxH "
                        "for a model trained on views rendered at another size than 640x480)")
    p.add_argument("--seqs", type=int, default=2, help="calibration sequences per preset (default 2)")
    p.add_argument("--frames", type=int, default=30, help="frames per calibration sequence (default 30)")
    p.add_argument("--presets", default=None, help="comma-separated presets (default: all five)")
    p.add_argument("--render-size", default=None, metavar="WxH",
                   help="camera image size of the calibration sequences (default: the size the model's training "
                        "data was rendered at, from its sidecar; 1280x960 is the paper's)")
    p.add_argument("--dry-run", action="store_true", help="fit and report, leave the sidecar as it is")
    p.add_argument("--remove", action="store_true", help="remove the model's calibration (plain argmax) and exit")
    p.add_argument("--json", default=None, help="write the fit's report here")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from linemark.commands.generate import parse_size
    from linemark.fileio import atomic_write_text
    from linemark.net.cache import build_cache, sized_cache_root
    from linemark.net.calibration import CalibrationSet, ClassCalibration, line_iou
    from linemark.net.data_plan import CALIB_SEED_BASE, PRESET_NAMES, calib_plan, ensure_sequences, sized_root
    from linemark.net.evaluate import CLASS_NAMES as ALL_CLASSES  # background first
    from linemark.net.runtime import LineMarkRuntime
    from linemark.net.sidecar import file_sha256, write_calibration

    if args.seqs < 1 or args.frames < 1:
        raise ConfigError(f"calibrate: --seqs ({args.seqs}) and --frames ({args.frames}) must be positive")
    presets = tuple(x.strip() for x in (args.presets or ",".join(PRESET_NAMES)).split(",") if x.strip())
    try:
        specs = calib_plan(presets, args.seqs, args.frames)
    except ValueError as exc:
        raise ConfigError(f"calibrate: --presets: {exc}") from None
    render_size = parse_size(args.render_size, "--render-size") if args.render_size else None
    rt = LineMarkRuntime.load(args.model)
    if args.remove:
        p = write_calibration(rt.path, None)
        print(f"removed the calibration from {p}")
        return 0
    rt.calibrated = False           # the probabilities are what is fitted; labels do not matter here
    progress = not args.no_progress
    render_size = render_size or rt.training_render_size    # by default rendered like its training data
    root = Path(args.root) if args.root else sized_root("runs/calib", render_size)
    by_preset: dict[str, CalibrationSet] = {}
    for s in specs:
        d = ensure_sequences([s], root / "seq", image_size=render_size, progress=progress)[0]
        c = build_cache(d, sized_cache_root(root / "cache", rt.input_size, rt.bev_shape) / d.name, rt.input_size, rt.bev_shape,
                        progress)
        cs = by_preset.setdefault(s.preset, CalibrationSet(rt.config.num_classes))
        for i in tqdm(range(len(c)), desc=f"calibrate {d.name}", disable=not progress, leave=False):
            out = rt.infer(list(np.asarray(c.fisheye[i])), np.asarray(c.bev[i]))
            cs.add(out.masks.probs, np.asarray(c.mask[i]))
    pooled = CalibrationSet.merged(by_preset.values())
    weights, before, after = pooled.fit()
    names = ALL_CLASSES[1:]    # the line classes, in the order of line_iou
    cmd = "linemark calibrate" + (f" --model {args.model}" if args.model else "") + (
        f" --root {args.root}" if args.root else "") + (
        f" --seqs {args.seqs}" if args.seqs != 2 else "") + (f" --frames {args.frames}" if args.frames != 30 else "") + (
        f" --presets {','.join(presets)}" if args.presets else "") + (
        f" --render-size {args.render_size}" if args.render_size else "")
    fitted_on = {"seed_base": CALIB_SEED_BASE, "presets": list(presets), "seqs_per_preset": args.seqs,
                 "frames_per_seq": args.frames, "frames": pooled.frames,
                 "render_size": list(render_size), "objective": "mean line IoU, pooled",
                 "grid": list(pooled.grid), "command": cmd}
    calib = ClassCalibration(weights, file_sha256(rt.path), fitted_on, tuple(before), tuple(after))
    report = {"model": str(rt.path), "class_weights": list(weights),
              "pooled": {"before": dict(zip(names, before.tolist(), strict=True)),
                         "after": dict(zip(names, after.tolist(), strict=True))},
              "presets": {}}
    print(f"class weights (background, parking, lane, median): {', '.join(f'{w:g}' for w in weights)}")
    print(f"{'calibration IoU':>16}: " + "  ".join(f"{n} {b:.3f} -> {a:.3f}" for n, b, a in zip(names, before, after, strict=True)))
    for p, cs in by_preset.items():
        b, a = line_iou(cs.confusion((1.0,) * len(weights))), line_iou(cs.confusion(weights))
        report["presets"][p] = {"before": dict(zip(names, b.tolist(), strict=True)),
                                "after": dict(zip(names, a.tolist(), strict=True))}
        print(f"{p:>16}: " + "  ".join(f"{n} {x:.3f} -> {y:.3f}" for n, x, y in zip(names, b, a, strict=True)))
    if args.json:
        atomic_write_text(args.json, json.dumps(report, indent=1, allow_nan=True))
    if args.dry_run:
        print("dry run: the sidecar is unchanged")
    else:
        print(f"wrote the calibration into {write_calibration(rt.path, calib.to_dict())}")
    return 0

"""``linemark export``: a training checkpoint (or an untrained registry config) -> ONNX + JSON sidecar.

Checks onnxruntime against torch on the same input and fails (exit 1) above ``--tolerance``.
Torch is imported inside :func:`run`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from linemark.errors import ConfigError


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("export", help="export LineMarkNet to ONNX (opset 17) with a parity check",
                       description="Export a trained checkpoint (or, with --untrained, a randomly initialised "
                                   "registry config for op counting) to ONNX plus its JSON sidecar, and check "
                                   "onnxruntime against torch.",
                       epilog="example: linemark export runs/small/ckpt/best.pt --out linemark/models/small.onnx")
    p.add_argument("checkpoint", nargs="?", help="training checkpoint (.pt)")
    p.add_argument("--out", required=True, help="output .onnx path (the sidecar goes next to it as .json)")
    p.add_argument("--untrained", metavar="CONFIG", help="export a random-weight model of this registry config")
    p.add_argument("--tolerance", type=float, default=1e-4, help="max abs diff torch vs onnxruntime (default 1e-4)")
    p.add_argument("--command", default=None,
                   help="training command to record in the sidecar (default: derived from the checkpoint's options, "
                        "every non-default flag of linemark train)")
    return p


def run(args: argparse.Namespace) -> int:
    from linemark.commands.train import command_for
    from linemark.net.export import export_onnx, export_untrained, load_checkpoint

    if args.untrained:
        res = export_untrained(args.untrained, args.out)
    else:
        if not args.checkpoint:
            raise ConfigError("export: give a checkpoint or --untrained CONFIG")
        model, ck = load_checkpoint(args.checkpoint)
        opts = ck.get("options", {})
        cmd = args.command or command_for(opts)
        training = {"command": cmd, "options": opts, "state": ck.get("state", {}), "val_metrics": ck.get("metrics"),
                    "checkpoint": Path(args.checkpoint).name}
        res = export_onnx(model, args.out, training=training)
    print(json.dumps(res))
    if not res["max_abs_diff"] <= args.tolerance:
        print(f"error: onnxruntime differs from torch by {res['max_abs_diff']:.3g} > {args.tolerance}")
        return 1
    return 0

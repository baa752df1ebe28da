"""``linemark eval``: score sequences with ground truth the way the paper does.

Prints Table 1 (FD and MD per landmark type), the Fig. 11 numbers (slope error dC0 and intercept
error dC1 without and with filtering: mean, 95th percentile, max), vehicle AP/AR at IoU 0.7 and the
segmentation IoU. Matching rule and JSON layout: docs/metrics.md. Sequences without ground truth are
reported as not scorable (exit 2 if none can be scored).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from linemark.commands.run import add_common, config_from_args
from linemark.fileio import atomic_write_text


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("eval", help="FD/MD per landmark type, dC0/dC1 with and without filtering, AP/AR, IoU",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog="examples:\n  linemark eval seqs/default_s101 seqs/default_s102 --perception gt --json out/eval.json\n"
                                     "  linemark eval seqs/occluded_s103 --perception gt-noisy --plot out/fig11.png")
    p.add_argument("sequences", type=Path, nargs="+", metavar="SEQ", help="sequence folder(s) with ground truth")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the report as JSON")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE.png", help="write the dC0/dC1 curves (Fig. 11)")
    p.add_argument("--count-hidden-paint", action="store_true",
                   help="count paint that the stitched BEV shows covered by a parked car as visible (the protocol "
                        "before session 16): lines seen only behind cars then count as missed (docs/metrics.md)")
    p.add_argument("--calibrated-masks", action="store_true",
                   help="with --perception net: fit the lines on the model's calibrated labels (linemark calibrate) "
                        "instead of its plain argmax (the default; docs/evaluation.md); runs serially")
    p.add_argument("--perception-cache", type=Path, default=None, metavar="DIR",
                   help="with --perception net: keep the network's outputs per frame in DIR and read them back on the "
                        "next eval of the same sequence and model, e.g. to compare --set values without running the "
                        "network again (linemark/net/frame_cache.py); runs serially")
    add_common(p)
    return p


def rule_from_args(args):
    """The matching rule of ``linemark eval`` (``MatchRule`` defaults, ``--count-hidden-paint``)."""
    from linemark.eval.matching import MatchRule

    return MatchRule(count_hidden_paint=bool(getattr(args, "count_hidden_paint", False)))


def run(args) -> int:
    from linemark.data.sequence import Sequence
    from linemark.errors import ConfigError
    from linemark.eval import NoGroundTruthError, evaluate_sequence, format_report, merge, report_json
    from linemark.scale.cli import eval_command, wants_sharded
    if args.calibrated_masks and args.perception != "net":
        raise ConfigError(f"--calibrated-masks: field 'perception' is {args.perception!r}; the calibrated labels are "
                          "the network's, so the flag needs --perception net")
    if (getattr(args, "model", None) is not None or args.calibrated_masks or args.perception_cache is not None
            or getattr(args, "refiner", "auto") != "auto"):
        args.executor = "serial"
    if wants_sharded(args):  # --executor local|ray: sharded, same numbers (linemark/scale, docs/scale.md)
        return eval_command(args)
    config = config_from_args(args)
    runtime = None
    if args.perception == "net":
        from linemark.net.runtime import LineMarkRuntime
        runtime = LineMarkRuntime.load(getattr(args, "model", None))
    evals, unscored = [], []
    for path in args.sequences:
        seq = Sequence.open(path)
        try:
            frames = None if args.frames is None else list(range(min(args.frames, len(seq))))
            evals.append(evaluate_sequence(seq, config, args.perception, args.seed, frames,
                                           progress=not args.no_progress, rule=rule_from_args(args), runtime=runtime,
                                           calibrated_masks=args.calibrated_masks,
                                           perception_cache=args.perception_cache,
                                           refiner=getattr(args, "refiner", "auto")))
            if evals[-1].cache_reads is not None:
                hits, misses = evals[-1].cache_reads
                print(f"perception cache {args.perception_cache}: {hits} frames read, {misses} inferred ({seq.name})",
                      file=sys.stderr)
        except NoGroundTruthError as exc:
            unscored.append(str(exc))
            print(f"cannot score: {exc}", file=sys.stderr)
    if not evals:
        raise NoGroundTruthError(f"{args.sequences[0]}: no sequence with ground truth to score")
    ev = merge(evals) if len(evals) > 1 else evals[0]
    d = report_json(ev)
    d["unscored"] = unscored
    print(format_report(d))
    write_outputs(ev, d, args)
    return 0


def write_outputs(ev, report: dict, args) -> None:
    """Write ``--json`` (the report dict, atomically) and ``--plot`` (the dC0/dC1 figure) if asked."""
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(report, indent=1))
        print(f"json: {args.json}")
    if args.plot is not None:
        from linemark.eval.report import save_plot  # matplotlib: only when a plot is asked for

        save_plot(ev, args.plot)
        print(f"plot: {args.plot}")

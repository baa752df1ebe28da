"""``linemark profile``: where the time goes on this machine, and what it would cost on a Snapdragon 820A.

Measured: the pipeline is run over N frames of a sequence (the demo sequence by default) and every stage
is reported with median / p95 / max and the peak memory. Simulated (``--sim 820a``): each configuration's
ONNX graph is counted node by node and put through a roofline of the chosen 820A unit; the CPU stages are
the measured host medians scaled to a Kryo core. The simulated numbers are a model, not a measurement.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from linemark.errors import ConfigError

DEFAULT_CONFIGS = "paper,small,nano"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "profile", help="per-stage timing on this machine and a simulated Snapdragon 820A timing",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
               "  linemark profile --frames 50 --json profile.json\n"
               "  linemark profile --sim 820a --unit gpu-fp16 --json profile.json\n"
               "  linemark profile --no-measure --sim 820a --configs paper,small,nano\n"
               "  linemark profile --no-measure --sim 820a --configs my_net.onnx --set dram_efficiency=0.5\n"
               "  linemark profile --constants")
    p.add_argument("--model", default="small", metavar="NAME|PATH",
                   help="network for the measured run: a registry name (paper, small, nano) or an .onnx file "
                        "(default: small, the shipped model)")
    p.add_argument("--frames", type=int, default=30, metavar="N", help="frames to time (default 30, after 1 warm-up)")
    p.add_argument("--sequence", type=Path, default=None, metavar="DIR",
                   help="sequence folder to run on (default: the demo sequence)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="write the profile as JSON (read by the studio's profiler panel; schema in docs/profiler.md)")
    p.add_argument("--perception", default="net", choices=("net", "gt", "gt-noisy"),
                   help="measured run: net = the ONNX model (default); gt / gt-noisy = ground truth, no network")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE",
                   help="also write the tables and the notes as Markdown (for reports and docs)")
    p.add_argument("--no-measure", action="store_true", help="skip the measured run (simulation only)")
    p.add_argument("--sim", default=None, metavar="PLATFORM", help="also simulate on PLATFORM (820a)")
    p.add_argument("--unit", default="gpu-fp16", choices=("gpu-fp32", "gpu-fp16", "dsp-int8"),
                   help="820A unit that runs the network in the simulation (default gpu-fp16)")
    p.add_argument("--configs", default=DEFAULT_CONFIGS, metavar="LIST",
                   help=f"comma-separated configs or .onnx files to simulate side by side (default {DEFAULT_CONFIGS})")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a platform constant (repeatable), e.g. --set gpu_dense_efficiency=0.3")
    p.add_argument("--input-shape", action="append", default=[], metavar="NAME=DxDxDxD",
                   help="fix a dynamic input of the .onnx files in --configs for counting, "
                        "e.g. --input-shape fisheye=4x3x960x1280")
    p.add_argument("--block-depth", type=int, default=1, metavar="N",
                   help="module-path depth of the per-block table (1 = sv_encoder, bev_encoder, ...)")
    p.add_argument("--constants", action="store_true", help="print the platform constants table and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def _parse_shapes(items: list[str]) -> dict[str, tuple[int, ...]]:
    out = {}
    for item in items:
        name, sep, dims = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name] = tuple(int(d) for d in dims.lower().split("x"))
        except ValueError:
            raise ConfigError(f"--input-shape {item!r}: expected NAME=DxDxD with integer dims") from None
    return out


def run(args: argparse.Namespace) -> int:
    from linemark.fileio import atomic_write_text
    from linemark.profile import report
    from linemark.profile.platforms import get_platform, parse_overrides

    platform = get_platform(args.sim or "820a").with_overrides(parse_overrides(args.overrides))
    if args.constants:
        print(platform.markdown())
        return 0
    if args.frames < 1:
        raise ConfigError(f"--frames {args.frames}: must be >= 1")
    measured = None
    if not args.no_measure:
        from linemark.profile.run import measure_pipeline

        measured = measure_pipeline(args.model, frames=args.frames, sequence=args.sequence,
                                    perception=args.perception, progress=not args.quiet)
        print(report.measured_table(measured))
    simulated = sims = None
    if args.sim:
        simulated, sims = _simulate(args, platform, measured)
    if measured is None and simulated is None:
        raise ConfigError("nothing to do: --no-measure without --sim")
    if args.json:
        atomic_write_text(args.json, report.dumps(report.profile_json(measured, simulated)))
        print(f"wrote {args.json}")
    if args.markdown:
        atomic_write_text(args.markdown, report.profile_markdown(measured, sims, platform))
        print(f"wrote {args.markdown}")
    return 0


def _simulate(args: argparse.Namespace, platform, measured) -> tuple[dict, dict]:
    from linemark.profile import report
    from linemark.profile.graphs import ExportUnavailable, resolve_graph
    from linemark.profile.opcount import count_model
    from linemark.profile.simulate import CPU_STAGES, simulate_pipeline

    cpu_ms, share = None, 1.0
    if measured is not None:
        cpu_ms = {s: measured.median_ms(s) for s in CPU_STAGES if measured.median_ms(s) is not None}
        share = measured.main_thread_cpu_share
    shapes = _parse_shapes(args.input_shape)
    sims, counts = {}, {}
    names = [c.strip() for c in args.configs.split(",") if c.strip()]
    if args.model.endswith(".onnx") and args.model not in names and not args.no_measure:
        names.append(args.model)  # the measured model is simulated too
    if not names:
        raise ConfigError("--configs: no configuration named (e.g. --configs paper,small,nano)")
    for name in names:
        try:
            src = resolve_graph(name, progress=not args.quiet)
        except ExportUnavailable as exc:  # e.g. 'paper' without torch: the other configs are still shown
            print(f"warning: {exc}; skipped", file=sys.stderr)
            continue
        own = shapes if name.endswith(".onnx") else {}  # --input-shape is for the user's files, not the registry
        gc = count_model(src.path, input_shapes=own or None)
        for issue in gc.issues:
            print(f"warning: {issue}", file=sys.stderr)
        fish, bev = src.fisheye_size, src.bev_size
        if len(own.get("fisheye", ())) == 4:
            fish = (own["fisheye"][3], own["fisheye"][2])
        if len(own.get("bev", ())) == 4:
            bev = (own["bev"][2], own["bev"][3])
        if fish is None or bev is None:
            print(f"warning: {src.path}: graph inputs: no fixed-size 'fisheye' [4,3,H,W] / 'bev' [1,3,H,W] input; "
                  "the pre-process and stitch stages omit it (pass --input-shape)", file=sys.stderr)
        sims[src.name] = simulate_pipeline(gc, platform, args.unit, config=src.name, fisheye_size=fish,
                                           bev_size=bev, measured_cpu_ms=cpu_ms, cpu_share=share,
                                           block_depth=args.block_depth)
        counts[src.name] = gc
    if not sims:
        raise ConfigError(f"--configs {args.configs}: none of them could be simulated (see the warnings)")
    print()
    print(report.sim_table(sims, platform))
    for sim in sims.values():
        print()
        print(report.blocks_table(sim))
        for note in sim.notes:
            print(f"  * {note}")
    return report.simulated_json(sims, counts, platform), sims

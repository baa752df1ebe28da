"""``linemark run``: the full pipeline over a sequence, writing per-frame results and, optionally, a
Rerun recording.

Writes ``DIR/frames/<index:06d>.json`` (one frame result each, format in docs/results_format.md) and
``DIR/summary.json`` (frames, configuration, mean stage times). With ``--rerun FILE.rrd``: images,
masks, boxes and lines per frame on the ``frame`` timeline, sigma / accepted per track and, where the
sequence has ground truth, the slope/intercept errors with and without filtering.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from linemark.errors import ConfigError, LineMarkError
from linemark.fileio import atomic_write_text
from linemark.results import STAGES, write_result


def add_common(p: argparse.ArgumentParser) -> None:
    """Options shared by run and eval (they map onto PipelineConfig)."""
    p.add_argument("--no-filter", action="store_true", help="publish the raw fits (no Kalman backend)")
    p.add_argument("--perception", default="net", choices=("net", "gt", "gt-noisy"),
                   help="net: the shipped ONNX model; gt: the frame's ground-truth mask and boxes; "
                        "gt-noisy: ground truth with seeded noise (docs/backend.md) (default: net)")
    p.add_argument("--fitting", default="oriented", choices=("oriented", "paper"),
                   help="oriented: orientation-robust Algorithm 1; paper: Algorithm 1 exactly (default: oriented)")
    p.add_argument("--scan-interval", type=int, default=None, metavar="PX", help="rows between scan lines (default 4)")
    p.add_argument("--sigma-threshold", type=float, default=None, metavar="PX",
                   help="reject detections whose inconsistency sigma exceeds this (default 8 px)")
    p.add_argument("--boundary-outward", type=float, default=None, metavar="M",
                   help="place the stationary-vehicle boundary line this many metres farther from the ego than its "
                        "cars' mean: a calibration of a perception's inward bias (default 0; docs/evaluation.md)")
    p.add_argument("--boundary-recentre", type=float, default=None, metavar="M",
                   help="with a key-point noise model, re-select each side's row of parked cars as those within M "
                        "metres of its median offset (0: the row anchored at the nearest car, as ground truth draws it; "
                        "default 0.8)")
    p.add_argument("--keypoint-std", default=None, metavar="F,R,L,R",
                   help="vehicle key-point noise (m) of the front, rear, left and right cameras: weights the views, the "
                        "row and the car filter (python -m linemark.eval.keypoints measures it; default: the perception's, "
                        "i.e. the network's sidecar; none for ground truth: plain means)")
    p.add_argument("--keypoint-cameras", default=None, metavar="CAMS",
                   help="comma-separated cameras whose vehicle key points the boundary line uses (default: all)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override one field of the fitting or backend config, e.g. --set backend.meas_ref_length_m=0 "
                        "or --set fitting.stroke_tolerance_px=8 (numbers, true/false, none; repeatable; applied after "
                        "the flags above; the fields and their defaults: docs/fitting.md, docs/backend.md)")
    p.add_argument("--model", default=None, metavar="NAME|PATH",
                   help="with --perception net: the model (a registry name or an .onnx with its sidecar; default: "
                        "the shipped model); runs in this process (--executor serial)")
    p.add_argument("--refiner", default="auto", metavar="auto|none|PATH",
                   help="with --perception net: the contact key-point refiner that re-reads the parked cars' key points "
                        "in the full-resolution views (linemark/net/keypoint_refiner.py). auto: the shipped one with the "
                        "shipped model, none with another; none: the network's key points; PATH: that refiner's .onnx "
                        "(with its sidecar); not auto: runs in this process (--executor serial)")
    p.add_argument("--seed", type=int, default=0, help="seed of the gt-noisy perception (default 0)")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="only the first N frames")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from linemark.scale.cli import add_executor_args
    add_executor_args(p)


def config_from_args(args):
    from linemark.backend import BackendConfig
    from linemark.errors import ConfigError
    from linemark.fitting import FittingConfig
    from linemark.pipeline import PipelineConfig

    extra = {} if args.scan_interval is None else {"scan_interval_px": args.scan_interval}
    if getattr(args, "boundary_outward", None) is not None:
        extra["boundary_outward_m"] = args.boundary_outward
    if getattr(args, "boundary_recentre", None) is not None:
        extra["boundary_recentre_m"] = args.boundary_recentre
    if getattr(args, "keypoint_std", None) is not None:
        try:
            extra["keypoint_std_m"] = tuple(float(v) for v in args.keypoint_std.split(","))
        except ValueError:
            raise ConfigError(f"--keypoint-std: field 'keypoint_std_m' must be four numbers F,R,L,R, got {args.keypoint_std!r}") from None
    if getattr(args, "keypoint_cameras", None) is not None:
        extra["keypoint_cameras"] = tuple(c.strip() for c in args.keypoint_cameras.split(",") if c.strip())
    fit = FittingConfig(method=args.fitting, **extra)
    be = BackendConfig() if args.sigma_threshold is None else \
        BackendConfig(sigma_threshold=args.sigma_threshold, gate_sigma=max(30.0, 3 * args.sigma_threshold))
    sections = with_overrides({"fitting": fit, "backend": be}, getattr(args, "overrides", None) or [])
    return PipelineConfig(fitting=sections["fitting"], backend=sections["backend"], filtering=not args.no_filter)


def with_overrides(sections: dict[str, object], items: list[str], option: str = "--set") -> dict[str, object]:
    """The configs ``sections`` (by name) with the ``SECTION.FIELD=VALUE`` items of ``option`` applied
    (:func:`parse_overrides`); the configs' own checks run again on the new values, so a bad one is a ConfigError
    naming its field."""
    out = dict(sections)
    for section, kw in parse_overrides(items, sections, option).items():
        out[section] = dataclasses.replace(out[section], **kw)
    return out


_SCALARS = {"float": float, "int": int, "bool": bool, "str": str}


def parse_overrides(items: list[str], sections: dict[str, object], option: str = "--set") -> dict[str, dict[str, object]]:
    """``--set SECTION.FIELD=VALUE`` strings -> {section: {field: typed value}} for the dataclass configs in
    ``sections`` (by name). A field's type is read from its annotation: float, int, bool (true/false/1/0),
    str, each optionally ``| None`` (``none``). ConfigError, naming the option and the field, for anything else."""
    out: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot or section not in sections:
            raise ConfigError(f"{option} {item!r}: expected SECTION.FIELD=VALUE with SECTION one of {', '.join(sections)}")
        fields = {f.name: f for f in dataclasses.fields(sections[section])}
        if name not in fields:
            raise ConfigError(f"{option} {item!r}: {section} config has no field '{name}'")
        kinds = [t.strip() for t in str(fields[name].type).split("|")]
        optional = "None" in kinds
        kinds = [t for t in kinds if t != "None"]
        if len(kinds) != 1 or kinds[0] not in _SCALARS:
            raise ConfigError(f"{option} {item!r}: field '{section}.{name}' ({fields[name].type}) cannot be set from the "
                              "command line")
        value = raw.strip()
        if optional and value.lower() == "none":
            out.setdefault(section, {})[name] = None
            continue
        kind = kinds[0]
        try:
            if kind == "bool":
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(value)
                typed: object = value.lower() in ("true", "1")
            else:
                typed = _SCALARS[kind](value)
        except ValueError:
            raise ConfigError(f"{option} {item!r}: field '{section}.{name}' needs {'an' if kind == 'int' else 'a'} {kind}"
                              f"{' or none' if optional else ''}, got {value!r}") from None
        out.setdefault(section, {})[name] = typed
    return out


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help="run the pipeline over a sequence: per-frame JSON results, optional Rerun recording",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog="examples:\n  linemark run seqs/default_s101 --out out/run --perception gt --rerun out/run.rrd\n"
                                     "  linemark run seqs/night_s7 --out out/night --no-filter")
    p.add_argument("sequence", type=Path, metavar="SEQ", help="sequence folder")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder for the frame results")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd", help="also write a Rerun recording")
    p.add_argument("--no-images", action="store_true", help="Rerun: do not log the fisheye images (smaller file)")
    add_common(p)
    return p


def run(args) -> int:
    from linemark.scale.cli import run_command, wants_sharded
    if getattr(args, "model", None) is not None or getattr(args, "refiner", "auto") != "auto":
        args.executor = "serial"
    if wants_sharded(args):  # --executor local|ray: sharded, same files (linemark/scale, docs/scale.md)
        return run_command(args)
    from tqdm import tqdm

    from linemark.data.sequence import Sequence
    from linemark.pipeline import Pipeline, make_perception

    seq = Sequence.open(args.sequence)
    if args.perception.startswith("gt") and not seq.has_ground_truth:
        raise ConfigError(f"{args.sequence}: perception '{args.perception}' needs ground truth and this sequence has none "
                          f"(sequence.json field 'has_ground_truth'); use --perception net")
    config = config_from_args(args)
    pipe = Pipeline(seq.rig, seq.bev_spec, config, make_perception(args.perception, args.seed, config.score_threshold,
                                                                    model=getattr(args, "model", None),
                                                                    refiner=getattr(args, "refiner", "auto")))
    sink = None
    if args.rerun is not None:
        from linemark.log.rerun_sink import RerunSink
        sink = RerunSink(args.rerun, seq.rig, seq.bev_spec, application_id="linemark_run", log_images=not args.no_images)
    n = len(seq) if args.frames is None else min(args.frames, len(seq))
    stage: dict[str, list[float]] = {k: [] for k in STAGES}
    done, skipped = 0, []
    try:
        for i in tqdm(range(n), desc=f"run {seq.name}", unit="frame", disable=args.no_progress):
            t = time.perf_counter()
            try:
                frame = seq[i]
            except LineMarkError as exc:
                skipped.append(f"frame {i}: {exc}")
                continue
            res = pipe.process(frame, decode_ms=(time.perf_counter() - t) * 1e3)
            write_result(args.out, res)
            if sink is not None:
                sink.log_frame(res, frame.images_list())
            for k in STAGES:
                stage[k].append(res.stage_ms.get(k, 0.0))
            done += 1
    finally:
        if sink is not None:
            sink.close()
    summary = {
        "format": "linemark.run_summary", "version": 1, "sequence": seq.name, "frames": done,
        "skipped": skipped, "perception": args.perception, "filtering": config.filtering,
        "config": dataclasses.asdict(pipe.config),     # (resolved with the perception's calibrations)
        "stage_ms_mean": {k: float(np.mean(v)) if v else 0.0 for k, v in stage.items()},
    }
    atomic_write_text(Path(args.out) / "summary.json", json.dumps(summary, indent=1))
    total = sum(summary["stage_ms_mean"].values())
    print(f"{done} frames -> {args.out}/frames/ ({total:.1f} ms/frame: "
          + ", ".join(f"{k} {v:.1f}" for k, v in summary["stage_ms_mean"].items()) + ")")
    if skipped:
        print(f"skipped {len(skipped)} unreadable frame(s); see summary.json")
    if args.rerun is not None:
        print(f"rerun recording: {args.rerun}")
    return 0

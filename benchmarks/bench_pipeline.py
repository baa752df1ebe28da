"""Benchmark: fitting + backend per frame, and the whole pipeline per frame by stage.

    python benchmarks/bench_pipeline.py SEQ [--frames 200] [--perception gt|gt-noisy|net] [--json FILE]

1. fitting + backend: wall and CPU (thread) time; the frames' perception outputs (ground-truth masks/boxes, or the network's) are computed
   first, then the pipeline's fitting stage (``Pipeline.fit_stage``: the parked cars and their variances, with the stitched
   BEV where the perception has one (the cars' contact-shadow refinement), ``fit_frame``) + ``LineTracker.step``
   (with the cars and the boundary rule, as ``Pipeline.process`` calls it) are timed alone over all frames
   (median, p95, max ms);
2. the whole pipeline (decode, stitch, preprocess, inference, postprocess, fitting, backend, publish) per
   frame through ``Pipeline.process`` (median and p95 per stage).
Run it on a quiet machine (other jobs inflate the numbers); it uses one process. It also prints a digest of
every raw and filtered line of part 1 (slope, intercept, extent, sigma to 7 decimals, type): a speed change
that keeps it changes no output.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import platform
import time

import machine_probe  # benchmarks/machine_probe.py (this script's folder is on sys.path)
import numpy as np

from linemark.backend import LineTracker
from linemark.data.sequence import Sequence
from linemark.errors import LineMarkError
from linemark.fitting import FittingConfig
from linemark.pipeline import Pipeline, PipelineConfig, make_perception
from linemark.results import STAGES


def outputs_digest(outputs) -> str:
    """16 hex digits of every raw and filtered line of ``outputs`` (``BackendOutput`` per frame)."""
    h = hashlib.sha256()
    for out in outputs:
        for d in (out.raw, out.filtered):
            for a in (d.slope_px_per_px, d.intercept_px, d.extent_m, d.sigma):
                h.update(np.round(np.asarray(a, float), 7).tobytes())
            h.update(np.asarray(d.type).tobytes())
    return h.hexdigest()[:16]


def fitting_overrides(items: list[str]) -> FittingConfig:
    """``FIELD=VALUE`` strings -> a FittingConfig with those fields (numbers as the field's type, true / false for
    a bool one); SystemExit with a one-line message naming the field for anything else."""
    types = {f.name: f.type for f in dataclasses.fields(FittingConfig)}
    kw = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in types:
            raise SystemExit(f"error: --fitting {item!r}: expected FIELD=VALUE with a FittingConfig field")
        if types[name] == "bool":
            if value.lower() not in ("true", "false"):
                raise SystemExit(f"error: --fitting {item!r}: field '{name}' needs true or false")
            kw[name] = value.lower() == "true"
            continue
        try:
            kw[name] = int(value) if types[name] == "int" else float(value)
        except ValueError:
            raise SystemExit(f"error: --fitting {item!r}: field '{name}' needs a number") from None
    return FittingConfig(**kw)


def stats(v) -> dict:
    v = np.asarray(v, float)
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max()), "n": int(len(v))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--perception", default="gt", choices=("gt", "gt-noisy", "net"))
    ap.add_argument("--model", default=None, help="network for --perception net (default: the shipped model)")
    ap.add_argument("--pipeline-frames", type=int, default=50, help="frames for the whole-pipeline timing")
    ap.add_argument("--repeat", type=int, default=3,
                    help="fitting is timed this many times per frame and the fastest kept (contention filter); "
                         "the stateful backend step runs once, its time is the fastest of --repeat copies of "
                         "the tracker fed the same frames")
    ap.add_argument("--fitting", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a FittingConfig field, e.g. --fitting contact_ratio=0 (the contact-shadow "
                         "refinement off); repeatable")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    fitting = fitting_overrides(a.fitting)
    probe = machine_probe.probe()
    print(machine_probe.describe(probe))
    try:
        seq = Sequence.open(a.sequence)
    except LineMarkError as e:
        raise SystemExit(f"error: {e}") from None
    n = min(a.frames, len(seq))
    cfg = PipelineConfig(fitting=fitting)
    perc = make_perception(a.perception, model=a.model)
    # 1. fitting + backend alone
    inputs = []
    stitcher = Pipeline(seq.rig, seq.bev_spec, cfg, perc).stitcher if perc.needs_images else None
    for i in range(n):
        f = seq[i] if perc.needs_images else None
        if f is None:
            from linemark.data.sequence import Frame
            f = Frame(i, float(seq.timestamps_s[i]), {}, seq.pose(i), seq.ground_truth(i))
            bev = None
        else:       # the network's masks and boxes, computed first (not timed here)
            bev = stitcher.stitch(f.images_list())
        masks, boxes, _ = perc(f, bev, seq.bev_spec)
        inputs.append((masks, boxes, f.T_world_ego, f.timestamp_s, bev))
    staged = Pipeline(seq.rig, seq.bev_spec, cfg, perc)     # its fitting stage (the perception's key-point cameras)
    # (the backend config as the pipeline resolved it with the perception's calibrations)
    trackers = [LineTracker(seq.bev_spec, staged.config.backend) for _ in range(max(a.repeat, 1))]
    rule = staged.boundary_rule

    def fit(masks, boxes, bev):
        fs = staged.fit_stage(masks, boxes, None, bev)
        return fs.cars_m, fs.cars_var_m2, fs.raw
    fit_ms, be_ms, cpu_ms, best_ms, outputs = [], [], [], [], []
    if inputs[0][0] is not None:
        fit(inputs[0][0], inputs[0][1], inputs[0][4])   # warm-up
        for masks, boxes, T, t, bev in inputs:
            c0, t0 = time.thread_time(), time.perf_counter()
            cars, var, raw = fit(masks, boxes, bev)
            t1 = time.perf_counter()
            outputs.append(trackers[0].step(raw, T, t, cars_m=cars, boundary_rule=rule, cars_var_m2=var))
            t2, c2 = time.perf_counter(), time.thread_time()
            fit_ms.append((t1 - t0) * 1e3)
            be_ms.append((t2 - t1) * 1e3)
            cpu_ms.append((c2 - c0) * 1e3)
            fits, steps = [(t1 - t0) * 1e3], [(t2 - t1) * 1e3]
            for tr in trackers[1:]:
                s0 = time.perf_counter()
                cars, var, raw = fit(masks, boxes, bev)
                s1 = time.perf_counter()
                tr.step(raw, T, t, cars_m=cars, boundary_rule=rule, cars_var_m2=var)
                s2 = time.perf_counter()
                fits.append((s1 - s0) * 1e3)
                steps.append((s2 - s1) * 1e3)
            best_ms.append(min(fits) + min(steps))
    # 2. whole pipeline by stage
    pipe = Pipeline(seq.rig, seq.bev_spec, cfg, perc)
    stage = {k: [] for k in STAGES}
    total = []
    m = min(a.pipeline_frames, len(seq))
    for i in range(m + 1 if m > 0 else 0):          # (--pipeline-frames 0: fitting + backend alone)
        t0 = time.perf_counter()
        f = seq[i % len(seq)]
        dec = (time.perf_counter() - t0) * 1e3
        res = pipe.process(f, decode_ms=dec)
        if i == 0:
            continue   # warm-up (LUT build, model load)
        for k in STAGES:
            stage[k].append(res.stage_ms[k])
        total.append(res.total_ms)
    out = {
        "sequence": seq.name, "perception": a.perception, "fitting_overrides": a.fitting, "machine": platform.processor() or platform.machine(),
        "fitting_ms": stats(fit_ms) if fit_ms else None, "backend_ms": stats(be_ms) if be_ms else None,
        "fitting_plus_backend_ms": stats(np.add(fit_ms, be_ms)) if fit_ms else None,
        "fitting_plus_backend_cpu_ms": stats(cpu_ms) if cpu_ms else None,
        "fitting_plus_backend_best_of_repeat_ms": stats(best_ms) if best_ms else None,
        "outputs_digest": outputs_digest(outputs) if outputs else None,
        "load_average": list(os.getloadavg()), "cpus": os.cpu_count(), "machine_probe": probe,
        "pipeline_stage_ms": {k: stats(v) for k, v in stage.items()} if total else None,
        "pipeline_total_ms": stats(total) if total else None,
    }
    if fit_ms:
        fb = out["fitting_plus_backend_ms"]
        print(f"fitting + backend per frame ({len(fit_ms)} frames): median {fb['median']:.3f} ms, "
              f"p95 {fb['p95']:.3f} ms, max {fb['max']:.3f} ms  (fitting median {out['fitting_ms']['median']:.3f}, "
              f"backend median {out['backend_ms']['median']:.3f}); CPU time median "
              f"{out['fitting_plus_backend_cpu_ms']['median']:.3f} ms, p95 "
              f"{out['fitting_plus_backend_cpu_ms']['p95']:.3f} ms; best of {a.repeat} per frame: median "
              f"{out['fitting_plus_backend_best_of_repeat_ms']['median']:.3f} ms, p95 "
              f"{out['fitting_plus_backend_best_of_repeat_ms']['p95']:.3f} ms; load average {out['load_average'][0]:.1f} "
              f"on {out['cpus']} CPUs")
        print(f"outputs digest {out['outputs_digest']} (every raw and filtered line of these frames)")
    if total:
        print(f"whole pipeline per frame ({m} frames, perception {a.perception}): median {out['pipeline_total_ms']['median']:.1f} ms")
        for k in STAGES:
            s = out["pipeline_stage_ms"][k]
            print(f"  {k:12s} median {s['median']:8.3f} ms   p95 {s['p95']:8.3f} ms")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()

"""Benchmark: what the contact-shadow refinement costs, fitting + backend per frame with it on and off.

    python benchmarks/bench_contact_ab.py SEQ [--frames 200] [--repeat 3] [--off FIELD=VALUE ...]

The network's masks and boxes and the stitched BEV of every frame are computed first (not timed). Then, in one
process, each frame's fitting stage (``Pipeline.fit_stage`` with the BEV) and backend step run for two pipelines
that differ only in ``FittingConfig.contact_ratio`` (the shipped 0.82 against 0: off; ``--off`` names other fields
for the second pipeline instead, e.g. ``--off contact_angled_outward_m=0`` for the angled-row step alone), interleaved frame by frame
and in alternating order, ``--repeat`` full passes; each frame keeps its fastest thread time. Prints the medians,
the p95s and their difference: machine noise moves both alike, so the difference is steadier than either figure
(``docs/benchmarks.md``).
"""

from __future__ import annotations

import argparse
import time

import machine_probe  # benchmarks/machine_probe.py (this script's folder is on sys.path)
import numpy as np
from bench_pipeline import fitting_overrides

from linemark.backend import LineTracker
from linemark.data.sequence import Sequence
from linemark.errors import LineMarkError
from linemark.fitting import FittingConfig
from linemark.pipeline import Pipeline, PipelineConfig, make_perception


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3, help="full passes; each frame keeps its fastest (default 3)")
    ap.add_argument("--off", action="append", default=[], metavar="FIELD=VALUE",
                    help="the second pipeline's FittingConfig fields (default: contact_ratio=0); repeatable")
    a = ap.parse_args()
    print(machine_probe.describe(machine_probe.probe()))
    try:
        seq = Sequence.open(a.sequence)
    except LineMarkError as e:
        raise SystemExit(f"error: {e}") from None
    perc = make_perception("net")
    spec = seq.bev_spec
    on = Pipeline(seq.rig, spec, PipelineConfig(), perc)
    off = Pipeline(seq.rig, spec, PipelineConfig(fitting=fitting_overrides(a.off) if a.off else FittingConfig(contact_ratio=0.0)),
                   perc)
    if on.config.fitting.keypoint_std_m is None:
        raise SystemExit("error: the network's sidecar has no key-point noise model: the refinement never runs")
    inputs = []
    for i in range(min(a.frames, len(seq))):
        f = seq[i]
        bev = on.stitcher.stitch(f.images_list())
        masks, boxes, _ = perc(f, bev, spec)
        inputs.append((masks, boxes, f.T_world_ego, f.timestamp_s, bev))
    pipes = {"on": on, "off": off}
    best = {k: np.full(len(inputs), np.inf) for k in pipes}
    for rep in range(max(a.repeat, 1)):
        trackers = {k: LineTracker(spec, p.config.backend) for k, p in pipes.items()}
        order = ("on", "off") if rep % 2 == 0 else ("off", "on")
        for i, (masks, boxes, T, t, bev) in enumerate(inputs):
            for k in order:
                p = pipes[k]
                t0 = time.thread_time()
                fs = p.fit_stage(masks, boxes, None, bev)
                cars, var, raw = fs.cars_m, fs.cars_var_m2, fs.raw
                trackers[k].step(raw, T, t, cars_m=cars, boundary_rule=p.boundary_rule, cars_var_m2=var)
                best[k][i] = min(best[k][i], time.thread_time() - t0)
    for k, v in best.items():
        print(f"fitting + backend, contact refinement {k:3s}: median {np.median(v) * 1e3:.3f} ms, "
              f"p95 {np.percentile(v, 95) * 1e3:.3f} ms ({len(v)} frames, best of {a.repeat}, thread time)")
    d = (best["on"] - best["off"]) * 1e3
    print(f"the difference ({', '.join(a.off) or 'contact_ratio=0'} off) costs {np.median(d):.3f} ms per frame (median of the per-frame differences; "
          f"p95 {np.percentile(d, 95):.3f} ms); ratio of medians {np.median(best['on']) / np.median(best['off']):.2f}")


if __name__ == "__main__":
    main()

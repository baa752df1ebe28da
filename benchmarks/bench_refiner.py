"""The contact key-point refiner's time per frame (``KeypointRefiner.refine``: selection, crops, the graph).

    python benchmarks/bench_refiner.py SEQ [--frames 100] [--refiner PATH] [--threads 1,2] [--json FILE]

The shipped network runs once over the first ``--frames`` frames of ``SEQ`` (its boxes are the refiner's input,
as in the pipeline); then ``KeypointRefiner.refine`` is timed on every frame, once per thread count, the counts
interleaved frame by frame so that both see the same minutes of this machine. Prints the median and p95 ms per
frame, the boxes refined per frame and the ms per box, with the machine probe (benchmarks/machine_probe.py) and
each thread count's median as a ratio to the first one's (the baseline). The network's own time per frame
(``inference`` of ``bench_pipeline.py``) is the yardstick: the refiner is part of ``postprocess``.
"""

from __future__ import annotations

import argparse
import json
import time

import machine_probe  # benchmarks/machine_probe.py (this script's folder is on sys.path)
import numpy as np
from tqdm import tqdm

from linemark.data.sequence import Sequence
from linemark.geometry.stitch import Stitcher
from linemark.net.keypoint_refiner import KeypointRefiner
from linemark.net.runtime import LineMarkRuntime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--refiner", default=None, help="the refiner's .onnx (default: the shipped one)")
    ap.add_argument("--threads", default="1,2", help="comma-separated onnxruntime thread counts to time")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    seq = Sequence.open(a.sequence)
    n = min(a.frames, len(seq))
    runtime = LineMarkRuntime.load(None)
    stitcher = Stitcher(seq.rig, seq.bev_spec)
    frames = []
    for i in tqdm(range(n), desc="network", unit="frame"):
        f = seq[i]
        views = f.images_list()
        out = runtime.infer(views, stitcher.stitch(views))
        frames.append((views, out.vehicles))
    threads = [int(t) for t in a.threads.split(",") if t]
    refiners = {t: KeypointRefiner.load(a.refiner, threads=t) for t in threads}
    for r in refiners.values():                     # warm-up
        r.refine(*frames[0], seq.rig)
    probe = machine_probe.probe()
    ms: dict[int, list[float]] = {t: [] for t in threads}
    boxes = []
    for views, veh in tqdm(frames, desc="refiner", unit="frame"):
        boxes.append(int(next(iter(refiners.values())).select(veh, seq.rig).sum()))
        for t, r in refiners.items():
            t0 = time.perf_counter()
            r.refine(views, veh, seq.rig)
            ms[t].append((time.perf_counter() - t0) * 1e3)
    base = float(np.median(ms[threads[0]]))
    rows = {}
    print(machine_probe.describe(probe))
    print(f"{seq.name}: {n} frames, {np.mean(boxes):.1f} boxes refined per frame (median {np.median(boxes):.0f})")
    for t in threads:
        v = np.asarray(ms[t])
        per_box = float(np.sum(v) / max(np.sum(boxes), 1))
        rows[t] = {"median_ms": float(np.median(v)), "p95_ms": float(np.percentile(v, 95)), "ms_per_box": per_box,
                   "ratio_to_first": float(np.median(v)) / base}
        print(f"  {t} thread(s): median {rows[t]['median_ms']:.2f} ms, p95 {rows[t]['p95_ms']:.2f} ms per frame, "
              f"{per_box:.2f} ms per box; {rows[t]['ratio_to_first']:.2f}x the {threads[0]}-thread median")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"sequence": a.sequence, "frames": n, "boxes_per_frame": float(np.mean(boxes)),
                       "probe": probe, "threads": rows}, fh, indent=1)


if __name__ == "__main__":
    main()

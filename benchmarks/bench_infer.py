"""onnxruntime inference time per frame of LineMarkNet configs (median of N runs after warm-up).

    python benchmarks/bench_infer.py                 # nano + small, 60 runs each, 2 threads
    python benchmarks/bench_infer.py --configs small --runs 100 --json out.json

``small`` uses the shipped model (linemark/models/small.onnx) when present; other configs (and small when
not shipped) are exported with random weights first, which needs torch (timing does not depend on the
weights). Reports the graph alone ("inference") and the whole ``LineMarkRuntime.infer`` call
(pre-processing + graph + CenterNet/mask post-processing) on 256x192 fisheye views and a 240x192 BEV.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import machine_probe  # benchmarks/machine_probe.py (this script's folder is on sys.path)
import numpy as np
from tqdm import tqdm

from linemark.net.runtime import MODELS_DIR, LineMarkRuntime


def model_path(name: str, tmp: Path) -> Path:
    shipped = MODELS_DIR / f"{name}.onnx"
    if shipped.is_file():
        return shipped
    from linemark.net.export import export_untrained  # needs torch

    p = tmp / f"{name}.onnx"
    export_untrained(name, p)
    return p


def bench(path: Path, runs: int, warmup: int, threads: int) -> dict:
    rt = LineMarkRuntime.load(path, threads=threads)
    W, H = rt.input_size
    rng = np.random.default_rng(0)
    fish = [rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(4)]
    bev = rng.integers(0, 255, (*rt.bev_shape, 3), dtype=np.uint8)
    from linemark.net.preprocess import to_network

    xf = to_network(np.stack(fish), rt.config.mean, rt.config.std)
    xb = to_network(bev[None], rt.config.mean, rt.config.std)
    for _ in range(warmup):
        rt.run_raw(xf, xb)
    graph, full = [], []
    for _ in tqdm(range(runs), desc=f"{rt.config.name}", leave=False):
        t = time.perf_counter()
        rt.run_raw(xf, xb)
        graph.append((time.perf_counter() - t) * 1e3)
    for _ in range(runs):
        t = time.perf_counter()
        rt.infer(fish, bev)
        full.append((time.perf_counter() - t) * 1e3)
    return {"config": rt.config.name, "model": path.name, "runs": runs, "threads": threads,
            "inference_ms_median": float(np.median(graph)), "inference_ms_p90": float(np.percentile(graph, 90)),
            "infer_call_ms_median": float(np.median(full)), "size_mb": path.stat().st_size / 2 ** 20,
            "load_avg_1min": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default="nano,small", help="comma-separated registry configs")
    ap.add_argument("--runs", type=int, default=60, help="timed runs (>= 50 for the model card)")
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args()
    probe = machine_probe.probe()
    print(machine_probe.describe(probe))
    res = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.configs.split(","):
            r = bench(model_path(name.strip(), Path(tmp)), args.runs, args.warmup, args.threads)
            r["machine_probe"] = probe
            res.append(r)
            print(f"{r['config']:>6}: graph median {r['inference_ms_median']:.1f} ms (p90 {r['inference_ms_p90']:.1f}), "
                  f"infer() median {r['infer_call_ms_median']:.1f} ms, {r['size_mb']:.1f} MB, "
                  f"load avg {r['load_avg_1min']:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

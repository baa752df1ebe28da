"""onnxruntime inference time per frame of LineMarkNet configs (median of N runs after warm-up).

    python benchmarks/bench_infer.py                 # nano + small, 60 runs each, 2 threads
    python benchmarks/bench_infer.py --configs small --runs 100 --json out.json
    python benchmarks/bench_infer.py --models linemark/models/small.onnx,runs/x/x.onnx   # A/B, interleaved

``small`` uses the shipped model (linemark/models/small.onnx) when present; other configs (and small when
not shipped) are exported with random weights first, which needs torch (timing does not depend on the
weights). ``--models`` times ONNX files against each other instead: one run of each in turn, so that all
see the same minutes of this machine, with each median's ratio to the first file's (the baseline). Reports the graph alone ("inference") and the whole ``LineMarkRuntime.infer`` call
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


def _inputs(rt: LineMarkRuntime) -> tuple[np.ndarray, np.ndarray]:
    from linemark.net.preprocess import to_network

    W, H = rt.input_size
    rng = np.random.default_rng(0)
    fish = np.stack([rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(4)])
    bev = rng.integers(0, 255, (1, *rt.bev_shape, 3), dtype=np.uint8)
    return to_network(fish, rt.config.mean, rt.config.std), to_network(bev, rt.config.mean, rt.config.std)


def compare(paths: list[Path], runs: int, warmup: int, threads: int) -> list[dict]:
    """Graph time of several model files, timed in turn run by run (A B C A B C ...). onnxruntime's
    busy-waiting is off: the idle sessions' threads would spin through the others' runs (with it on, five
    sessions timed this way ran at 50-57 ms against 22 ms for one alone)."""
    rts = [LineMarkRuntime.load(p, threads=threads, spinning=False) for p in paths]
    xs = [_inputs(rt) for rt in rts]
    for rt, x in zip(rts, xs, strict=True):
        for _ in range(warmup):
            rt.run_raw(*x)
    times: list[list[float]] = [[] for _ in rts]
    for _ in tqdm(range(runs), desc="A/B", leave=False):
        for k, (rt, x) in enumerate(zip(rts, xs, strict=True)):
            t = time.perf_counter()
            rt.run_raw(*x)
            times[k].append((time.perf_counter() - t) * 1e3)
    base = float(np.median(times[0]))
    return [{"model": str(p), "config": rt.config.name, "runs": runs, "threads": threads,
             "inference_ms_median": float(np.median(t)), "inference_ms_p90": float(np.percentile(t, 90)),
             "ratio_to_baseline": float(np.median(t)) / base, "size_mb": p.stat().st_size / 2 ** 20}
            for p, rt, t in zip(paths, rts, times, strict=True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default="nano,small", help="comma-separated registry configs")
    ap.add_argument("--runs", type=int, default=60, help="timed runs (>= 50 for the model card)")
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--models", default=None,
                    help="comma-separated .onnx files (with sidecars) to time against the first, interleaved")
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args()
    probe = machine_probe.probe()
    print(machine_probe.describe(probe))
    if args.models:
        paths = [Path(m.strip()) for m in args.models.split(",") if m.strip()]
        for p in paths:
            if not p.is_file():
                raise SystemExit(f"bench_infer: --models: {p}: no such file")
        res = compare(paths, args.runs, args.warmup, args.threads)
        for r in res:
            print(f"{r['model']}: graph median {r['inference_ms_median']:.1f} ms (p90 {r['inference_ms_p90']:.1f}), "
                  f"x{r['ratio_to_baseline']:.3f} of the baseline {paths[0]}")
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=1))
        return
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

"""How good is the roofline method where we *can* measure? Predict onnxruntime's time on this host.

The 820A numbers of ``linemark profile --sim 820a`` cannot be checked without the board. This script
applies the same per-node roofline (:mod:`linemark.profile.roofline`) with this host's own measured
peaks (float32 GEMM GFLOP/s via numpy, copy bandwidth) and efficiency 1, and compares the prediction
with onnxruntime's measured median on the same graphs. The ratio measured/predicted says how much
slower real kernels are than the roofline's bound on a machine we can see.

Everything runs on one thread and is timed with ``time.thread_time`` (CPU time of this thread), so
other processes competing for the cores (a shared machine) do not inflate the numbers.

    python benchmarks/roofline_host_check.py [--configs small,nano] [--runs 20]
"""

from __future__ import annotations

import argparse
import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported

import time  # noqa: E402

import numpy as np  # noqa: E402

clock = time.thread_time


def host_peak_flops(n: int = 1024, reps: int = 10) -> float:
    a = np.random.default_rng(0).standard_normal((n, n), dtype=np.float32)
    b = a.copy()
    a @ b  # warm-up
    best = float("inf")
    for _ in range(reps):
        t = clock()
        a @ b
        best = min(best, clock() - t)
    return 2 * n**3 / best


def host_bandwidth(nbytes: int = 256 << 20, reps: int = 5) -> float:
    src = np.ones(nbytes // 4, np.float32)
    dst = np.empty_like(src)
    best = float("inf")
    for _ in range(reps):
        t = clock()
        np.copyto(dst, src)
        best = min(best, clock() - t)
    return 2 * nbytes / best  # read + write


def ort_median_ms(path, runs: int) -> float:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1  # the calling thread does all the work: thread_time sees it
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    feeds = {i.name: np.zeros([d if isinstance(d, int) else 1 for d in i.shape], np.float32) for i in sess.get_inputs()}
    sess.run(None, feeds)
    ts = []
    for _ in range(runs):
        t = clock()
        sess.run(None, feeds)
        ts.append((clock() - t) * 1e3)
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default="small,nano")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--launch-us", type=float, default=5.0, help="per-kernel overhead assumed for the host")
    args = ap.parse_args()

    from linemark.net.export import export_untrained
    from linemark.paths import cache_dir
    from linemark.profile.opcount import count_model
    from linemark.profile.roofline import ComputeUnit, simulate_graph

    peak, bw = host_peak_flops(), host_bandwidth()
    unit = ComputeUnit("host", "this host (measured peaks)", peak, 1.0, 1.0, bw, 4, args.launch_us * 1e-6, 0.0)
    print(f"host, one thread (CPU time): GEMM peak {peak / 1e9:.1f} GFLOP/s, copy bandwidth {bw / 1e9:.1f} GB/s, "
          f"load {os.getloadavg()[0]:.2f}")
    print(f"{'config':8} {'GMAC':>8} {'roofline ms':>12} {'onnxruntime ms':>15} {'measured/roofline':>18}")
    for name in args.configs.split(","):
        path = cache_dir() / "roofline_check" / f"{name}.onnx"
        if not path.is_file():
            export_untrained(name, path)  # with weights: onnxruntime needs them
        gc = count_model(path)
        pred = simulate_graph(gc, unit).total_s * 1e3
        meas = ort_median_ms(path, args.runs)
        print(f"{name:8} {gc.total_macs / 1e9:8.3f} {pred:12.2f} {meas:15.2f} {meas / pred:18.2f}")


if __name__ == "__main__":
    main()

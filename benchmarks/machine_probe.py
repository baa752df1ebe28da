"""How fast this machine is right now: a fixed single-threaded workload, timed.

The development machine is a shared virtual machine whose speed swings by a third to a half within an
hour with nothing else running on it (session 7: the studio's CPU per played frame went from 79 to 122 ms
for the same code within 30 minutes). A benchmark number means little without the machine's state beside
it, so ``bench_studio.py`` prints this probe before and after its measurements, ``bench_infer.py`` and
``bench_pipeline.py`` before theirs, and ``docs/benchmarks.md`` quotes it from session 7 on.

The workload mixes what the pipeline does on one core: NumPy sorting and element-wise arithmetic on a
few hundred kB (cache-resident work), an interpreted Python loop (the fitting's and the backend's
overhead) and OpenCV image work on a 640x480 image with OpenCV's threads off (restored afterwards).
Its time on this machine at its fastest observed state is :data:`REFERENCE_MS`; ``slowdown`` is the
measured median over it (1.0 = as fast as the reference, 1.4 = every CPU-bound number is ~40 % higher).

    python benchmarks/machine_probe.py [--reps 25]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

REFERENCE_MS = 18.0  # about the fastest median of this probe alone on the development machine (session 7); see above


def _workload(rng_state: int = 0) -> float:
    import cv2

    rng = np.random.default_rng(rng_state)
    a = rng.random(100_000)
    img = rng.integers(0, 256, (480, 640, 3), np.uint8)
    t0 = time.perf_counter()
    for _ in range(8):
        b = np.sort(a)
        b *= 1.5
        b += a
    s = 0
    for i in range(150_000):
        s += i & 7
    for _ in range(4):
        cv2.resize(img, (256, 192), interpolation=cv2.INTER_AREA)
        cv2.GaussianBlur(img, (5, 5), 0)
    return (time.perf_counter() - t0) * 1e3


def _timed(reps: int) -> list[float]:
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        _workload()  # warm-up (page faults, caches)
        return [_workload(k) for k in range(reps)]
    finally:
        cv2.setNumThreads(threads)


def probe(reps: int = 25, parallel: int = 2) -> dict[str, float]:
    """The workload ``reps`` times on one core, then in ``parallel`` processes at once (both cores busy,
    as while the studio plays: it shows what one core loses when the other one works, e.g. to a
    hyper-thread sibling or the host). Returns ``probe_ms`` (median alone), ``min_ms``/``max_ms``,
    ``loaded_ms`` (median of all runs of the parallel processes) and ``slowdown`` (``probe_ms`` /
    :data:`REFERENCE_MS`), ``loaded_slowdown`` (``loaded_ms`` / ``probe_ms``)."""
    ms = _timed(reps)
    med = float(np.median(ms))
    out = {"probe_ms": med, "min_ms": float(min(ms)), "max_ms": float(max(ms)), "slowdown": med / REFERENCE_MS}
    if parallel > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(parallel) as pool:
            runs = pool.map(_timed, [reps] * parallel)
        loaded = float(np.median([x for r in runs for x in r]))
        out.update(loaded_ms=loaded, loaded_slowdown=loaded / med)
    return out


def describe(p: dict[str, float]) -> str:
    s = (f"machine probe {p['probe_ms']:.1f} ms on one core (range {p['min_ms']:.1f}-{p['max_ms']:.1f}; "
         f"{p['slowdown']:.2f}x the {REFERENCE_MS:.0f} ms reference)")
    if "loaded_ms" in p:
        s += f", {p['loaded_ms']:.1f} ms with both cores busy ({p['loaded_slowdown']:.2f}x)"
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=25, help="timed repetitions (default 25, about half a second)")
    print(describe(probe(ap.parse_args().reps)))


if __name__ == "__main__":
    main()

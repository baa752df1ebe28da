"""Studio responsiveness (issue 8, "Must show" 2), with a real headless Chromium as the client.

1. **Frame step, cached results**: both runs computed for every frame first; then the client steps
   frame by frame. Measured on the server: from the step intent being posted to the session's
   redraw flushed to the websocket (``ClientSession.step_ms``). Target: <= 100 ms.
2. **Live playback**: the pipeline's cache is invalidated (a parameter change re-runs the run from
   frame 0), then the client plays at a requested 30 fps while the worker computes each frame just
   ahead of it. Measured: frames shown per second over the run. Target: >= 10 frames/s.

    python benchmarks/bench_studio.py [--seq PATH] [--steps 40] [--json out.json]

With no ``--seq`` it runs on the built-in demo sequence. Prints a table and (optionally) JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms, float)
    return {"n": int(len(a)), "median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)),
            "max_ms": float(a.max())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", default=None, help="sequence folder (default: the built-in demo)")
    ap.add_argument("--steps", type=int, default=40, help="frame steps to time (default 40)")
    ap.add_argument("--play-frames", type=int, default=None, help="frames to play (default: the whole sequence)")
    ap.add_argument("--json", default=None, help="write the numbers to this JSON file")
    ap.add_argument("--perception", default="auto", choices=("auto", "net", "gt"),
                    help="perception of the live pipeline (default auto: the shipped network if present)")
    args = ap.parse_args(argv)

    from linemark_studio.app import StudioApp
    from linemark_studio.headless import Browser, wait_until
    from linemark_studio.source import SequenceSource, demo_sequence_path

    seq = Path(args.seq) if args.seq else demo_sequence_path()
    src = SequenceSource.open(seq)
    n = len(src)
    labels = tempfile.mkdtemp(prefix="bench-studio-labels-")
    from linemark_studio.app import DEFAULT_RUNS
    from linemark_studio.runner import resolve_perception

    runs = {k: replace(v, perception=args.perception) for k, v in DEFAULT_RUNS.items()}
    app = StudioApp(src, annotations_root=labels, roots=[seq], port=0, runs=runs)
    browser = Browser()
    out: dict = {"sequence": src.name, "frames": n, "image_size": list(src.image_size),
                 "perception": resolve_perception(args.perception), "load_average_start": os.getloadavg()[0]}
    try:
        t0 = time.perf_counter()
        for run in app.worker.run_names:
            app.worker.want("bench", n - 1)
            if app.worker.wait_for(run, n - 1, timeout=600) is None:
                raise SystemExit(f"run {run} did not finish")
        app.worker.forget("bench")
        out["pipeline_all_frames_s"] = time.perf_counter() - t0
        page, s = browser.page(app)
        wait_until(lambda: s.step_ms, 30, "first frame drawn")
        # ---- 1. frame steps on cached results
        s.step_ms.clear()
        steps = min(args.steps, n - 1)
        for k in range(steps):
            s.post("step", 1)
            wait_until(lambda k=k: len(s.step_ms) >= k + 1, 10, f"step {k + 1}")
            time.sleep(0.05)
        out["step_cached"] = _stats(s.step_ms)
        out["step_cached_cpu"] = _stats(s.step_cpu_ms[-steps:])
        out["step_redraw_only"] = _stats(s.drawer.redraw_ms[-steps:])
        # ---- 2. live playback with the pipeline running (cache invalidated)
        s.post("goto", 0)
        wait_until(lambda: s.state.frame == 0, 10, "back to frame 0")
        p = app.worker.params("A")
        app.post_params("A", sigma_threshold=p.sigma_threshold + 0.5)  # re-runs run A from frame 0
        wait_until(lambda: app.worker.progress("A") <= 1, 10, "run A invalidated")
        s.panels.timeline.fps.value = 30
        play_n = min(args.play_frames or n, n)
        s.frames_shown.clear()
        computed_before = app.worker.frames_done
        busy_before = app.worker.busy_s
        cpu_before = app.worker.busy_cpu_s
        draw_cpu_before = len(s.step_cpu_ms)
        t0 = time.perf_counter()
        s.post("play", True)
        wait_until(lambda: s.state.playing, 10, "playback started")
        wait_until(lambda: s.state.frame >= play_n - 1 or not s.state.playing, 300, "playback to the end")
        wall = time.perf_counter() - t0
        shown = [f for _, f in s.frames_shown]
        fr = app.worker.frames_done - computed_before
        out["playback_live"] = {
            "frames_shown": len(set(shown)), "wall_s": wall, "fps": (len(set(shown)) - 1) / wall if wall else 0.0,
            "frames_computed_meanwhile": fr,
            "pipeline_ms_per_frame": 1e3 * (app.worker.busy_s - busy_before) / max(fr, 1),
            "pipeline_cpu_ms_per_frame": 1e3 * (app.worker.busy_cpu_s - cpu_before) / max(fr, 1),
            "draw_cpu_ms_per_frame": float(np.median(s.step_cpu_ms[draw_cpu_before:] or [0.0])),
            "requested_fps": 30,
        }
        s.post("play", False)
        app.post_params("A", sigma_threshold=p.sigma_threshold)
    finally:
        browser.close()
        app.stop()
    st, pl = out["step_cached"], out["playback_live"]
    print(f"sequence {out['sequence']}: {n} frames at {out['image_size'][0]}x{out['image_size'][1]}")
    print(f"frame step, cached results (server, intent -> flushed views): median {st['median_ms']:.1f} ms, "
          f"p95 {st['p95_ms']:.1f} ms, max {st['max_ms']:.1f} ms over {st['n']} steps  [target <= 100 ms]")
    c = out["step_cached_cpu"]
    print(f"  of which CPU time of the session thread: median {c['median_ms']:.1f} ms, p95 {c['p95_ms']:.1f} ms")
    print(f"live playback with the pipeline running: {pl['fps']:.1f} frames/s over {pl['frames_shown']} frames "
          f"({pl['wall_s']:.1f} s; pipeline {pl['pipeline_ms_per_frame']:.1f} ms/frame)  [target >= 10 frames/s]")
    cpu = pl["pipeline_cpu_ms_per_frame"] + pl["draw_cpu_ms_per_frame"]
    print(f"  CPU per played frame: pipeline {pl['pipeline_cpu_ms_per_frame']:.1f} ms + drawing "
          f"{pl['draw_cpu_ms_per_frame']:.1f} ms = {cpu:.1f} ms (capacity {1e3 / max(cpu, 1e-3):.0f} frames/s "
          f"on an otherwise idle core); load average {os.getloadavg()[0]:.1f}, perception {out['perception']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    ok = st["p95_ms"] <= 100.0 and pl["fps"] >= 10.0
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

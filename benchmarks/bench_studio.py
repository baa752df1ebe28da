"""Studio responsiveness (issue 8, "Must show" 2), with a real headless Chromium as the client.

1. **Frame step, cached results**: both runs computed for every frame first; then the client steps
   frame by frame. Measured on the server: from the step intent being posted to the session's
   redraw flushed to the websocket (``ClientSession.step_ms``). Target: <= 100 ms.
2. **Live playback**, ``--plays`` times per perception (default 3, the median reported in full; perceptions
   ``gt`` and ``net`` by default): run A's parameters change
   (its perception is set, its sigma threshold nudged), which throws away its cached results from frame
   0; the worker is held until the client presses play at a requested 30 fps, so every played frame is
   computed by the full pipeline while playing (checked: no frame skipped, no error, the perception of
   each result). Measured: frames shown per second. Target: >= 10 frames/s.

   Wall-clock frames/s depend on what else runs on the machine, so each playback also reports the
   **CPU time per played frame**: the studio process by thread (prepare = decode + stitch + the
   perception stage run ahead; worker = fitting + backend; session = drawing, JPEG encoding, GUI;
   native = onnxruntime's pool; stitch pool; viser's event loop) and the headless browser (all its
   processes). ``capacity`` = 2 cores / CPU per frame is what an otherwise idle 2-core machine can
   reach, counting the browser's CPU as measured or the studio alone; ``serial`` = 1 / the busiest
   thread's CPU per frame bounds it too. The browser's share is elastic: viser's client renders
   continuously for 250 ms after every scene update (so without a pause while playing at >= 4
   frames/s), software-rendered in headless Chromium, and takes whatever CPU is left; the slower the
   frames come, the more CPU per frame it shows.
3. **CPU budget by part** (single-threaded microbenchmark on a few frames, process CPU time, so
   onnxruntime's and the stitcher's own threads are included): decode, stitch, display resize,
   the network graph, the network's pre/post-processing (resizes, normalisation, probability maps
   resized to the BEV and their argmax, box decoding), fitting + backend. Drawing parts come from the
   live playback (``BoardDrawer.cpu_s``).

    python benchmarks/bench_studio.py [--seq PATH] [--steps 40] [--perception gt,net] [--plays 3] [--json out.json]

With no ``--seq`` it runs on the built-in demo sequence. Prints a table and (optionally) JSON. The exit
status is 0 when the step p95 and the wall-clock playback frames/s of the last perception meet their
targets (on a loaded machine the wall-clock number can miss while the capacity meets it).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import machine_probe  # benchmarks/machine_probe.py (this script's folder is on sys.path)
import numpy as np

CORES = 2  # the development machine the target is set for


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms, float)
    return {"n": int(len(a)), "median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)),
            "max_ms": float(a.max())}


# ------------------------------------------------------------------ CPU accounting
_GROUPS = ((r"^linemark-studio-prepare", "prepare"), (r"^linemark-studio-worker", "worker"),
           (r"^studio-client-", "session"), (r"^linemark-stitch", "stitch pool"), (r"^MainThread$", "bench"))


def thread_cpu() -> dict[str, float]:
    """CPU seconds so far of this process's threads, grouped (Linux /proc; else the whole process);
    ``"tid <n>"`` entries: each thread on its own (for the serial bound)."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    out: dict[str, float] = {}
    try:
        tck = os.sysconf("SC_CLK_TCK")
        tids = os.listdir("/proc/self/task")
    except (OSError, ValueError, AttributeError):
        return {"process": time.process_time()}
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        cpu = (int(fields[11]) + int(fields[12])) / tck
        name = names.get(int(tid))
        if name is None:
            group = "native (onnxruntime, cv2)"
        else:
            group = next((g for pat, g in _GROUPS if re.search(pat, name)), "viser + other")
        out[group] = out.get(group, 0.0) + cpu
        out[f"tid {tid}"] = cpu
    return out


class BrowserCpu:
    """CPU seconds of the browser: every child process of this one (Playwright's driver, chromium),
    in all and by chromium process type (``--type=renderer``, ``gpu-process``, ...; ``browser`` for the
    main process, ``driver`` for Playwright's node driver)."""

    def __init__(self):
        try:
            import psutil

            self._procs = psutil.Process().children(recursive=True)
        except Exception:
            self._procs = []

    @staticmethod
    def _kind(p) -> str:
        try:
            cmd = " ".join(p.cmdline())
        except Exception:
            return "other"
        m = re.search(r"--type=([\w-]+)", cmd)
        if m:
            return m.group(1)
        return "browser" if "chrom" in cmd else "driver"

    def by_kind(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for p in self._procs:
            try:
                c = p.cpu_times()
            except Exception:
                continue
            k = self._kind(p)
            out[k] = out.get(k, 0.0) + c.user + c.system
        return out

    def __call__(self) -> float | None:
        if not self._procs:
            return None
        return sum(self.by_kind().values())


# ------------------------------------------------------------------ 3. CPU budget by part
def parts_budget(src, perception: str, frames: int = 8) -> dict[str, float]:
    """CPU ms per frame of each part of the per-frame work, measured one part at a time."""
    import cv2

    import linemark.pipeline as mod
    from linemark.geometry.rig import CAMERA_ORDER
    from linemark_studio.runner import PipelineRunner, StudioParams, shared_perception

    idx = list(range(min(frames, len(src))))
    seq = src.seq
    out: dict[str, float] = {}

    def cpu(fn, reps: int = 1) -> float:
        fn(idx[0])  # warm up
        c0 = time.process_time()
        for _ in range(reps):
            for i in idx:
                fn(i)
        return 1e3 * (time.process_time() - c0) / (reps * len(idx))

    frames_ = {i: seq[i] for i in idx}
    out["decode (4 JPEG + GT)"] = cpu(lambda i: seq[i])
    bevs = {i: src.stitcher.stitch(frames_[i].images) for i in idx}
    out["stitch"] = cpu(lambda i: src.stitcher.stitch(frames_[i].images))
    dw, dh = src.display_size
    out["display resize"] = cpu(lambda i: [cv2.resize(frames_[i].images[c], (dw, dh), interpolation=cv2.INTER_AREA)
                                           for c in CAMERA_ORDER])
    perc = shared_perception(mod, perception, 0.3)
    rt = getattr(perc, "runtime", None)
    total = cpu(lambda i: perc(frames_[i], bevs[i], src.bev_spec)) if rt is None else None
    if rt is not None:
        from linemark.net.preprocess import resize_for_network, to_network

        W, H = rt.input_size
        xs = {}
        for i in idx:
            views = frames_[i].images_list()
            xs[i] = (to_network(np.stack([resize_for_network(v, (H, W)) for v in views]), rt.config.mean, rt.config.std),
                     to_network(resize_for_network(bevs[i], rt.bev_shape)[None], rt.config.mean, rt.config.std))
        # the whole perception and the graph alone, alternated frame by frame so that both see the same
        # machine (timed one after the other, a busy minute in one of them showed up as pre/post time)
        perc(frames_[idx[0]], bevs[idx[0]], src.bev_spec)
        whole = graph = 0.0
        for i in idx:
            c0 = time.process_time()
            perc(frames_[i], bevs[i], src.bev_spec)
            c1 = time.process_time()
            rt.run_raw(*xs[i])
            c2 = time.process_time()
            whole, graph = whole + c1 - c0, graph + c2 - c1
        out["network graph (onnxruntime)"] = 1e3 * graph / len(idx)
        out["network pre/post-processing"] = 1e3 * max(whole - graph, 0.0) / len(idx)
    else:
        out[f"perception ({perception})"] = total
    fds = {i: src.frame(i) for i in idx}
    warm = PipelineRunner(src, StudioParams(perception=perception))
    warm.process(fds[idx[0]])  # first call: imports, caches
    runner = PipelineRunner(src, StudioParams(perception=perception))
    prepared = {i: runner.prepare(fds[i]) for i in idx}
    c0 = time.process_time()
    for i in idx:  # in order: the backend is stateful
        runner.process(fds[i], prepared[i])
    out["fitting + backend"] = 1e3 * (time.process_time() - c0) / len(idx)
    return out


# ------------------------------------------------------------------ 2. live playback
def playback(app, s, perception: str, play_n: int, base_sigma: float) -> dict:
    from linemark_studio.headless import wait_until

    w = app.worker
    s.post("play", False)
    w.pause(True)  # nothing is computed before play is pressed
    s.post("goto", 0)
    wait_until(lambda: s.state.frame == 0 and not s.state.playing, 60, "back to frame 0")
    p = w.params("A")
    sigma = base_sigma + 0.5 if p.sigma_threshold == base_sigma else base_sigma
    app.post_params("A", perception=perception, sigma_threshold=sigma)  # re-runs run A from frame 0
    wait_until(lambda: w.progress("A") == 0, 60, "run A invalidated")
    s.panels.timeline.fps.value = 30
    time.sleep(0.5)
    s.frames_shown.clear()
    # (getattr: the same numbers can be taken of an older studio, for before/after comparisons)
    done0, busy0, wcpu0, pcpu0 = w.frames_done, w.busy_s, w.busy_cpu_s, getattr(w, "prepare_cpu_s", 0.0)
    draw0 = dict(getattr(s.drawer, "cpu_s", {k: 0.0 for k in ("compose", "upload", "panels", "flush")}))
    composed0 = getattr(s.drawer, "composed", 0)
    browser = BrowserCpu()
    b0, bk0, th0, c0 = browser(), browser.by_kind(), thread_cpu(), time.process_time()
    t0 = time.perf_counter()
    w.pause(False)
    s.post("play", True)
    last = play_n - 1
    wait_until(lambda: s.state.playing, 60, "playback started")
    wait_until(lambda: any(f >= last for _, f in s.frames_shown[-3:]) or not s.state.playing, 600, "playback to the end")
    shown_at = [(t, f) for t, f in s.frames_shown if f >= 1]
    wall = (shown_at[-1][0] - t0) if shown_at else time.perf_counter() - t0
    cpu, th1, b1, bk1 = time.process_time() - c0, thread_cpu(), browser(), browser.by_kind()
    s.post("play", False)
    shown = [f for _, f in shown_at]
    played = len(set(shown))
    computed = w.frames_done - done0
    res = [w.result("A", f) for f in sorted(set(shown))]
    problems = []
    if sorted(set(shown)) != list(range(1, last + 1)) or shown != sorted(shown):
        problems.append(f"frames shown are not 1..{last} in order: {shown[:8]}...")
    if computed < last + 1:
        problems.append(f"only {computed} frames computed while playing {played}")
    bad = [r.index for r in res if r is None or r.error or r.perception != perception or "fitting" not in r.stage_ms]
    if bad:
        problems.append(f"frames {bad[:5]} not computed by the pipeline with perception {perception}")
    per = max(played, 1)
    threads = {k: 1e3 * (th1[k] - th0.get(k, 0.0)) / per for k in th1}
    busiest = max((v for k, v in threads.items() if k.startswith("tid ")), default=0.0)
    threads = dict(sorted(((k, v) for k, v in threads.items() if v > 0.05 and not k.startswith("tid ")),
                          key=lambda kv: -kv[1]))
    server = 1e3 * cpu / per
    browser_ms = None if b0 is None or b1 is None else 1e3 * (b1 - b0) / per
    total = server + (browser_ms or 0.0)
    draw = {k: 1e3 * (getattr(s.drawer, "cpu_s", draw0)[k] - draw0[k]) / per for k in draw0}
    return {
        "perception": perception, "frames_played": played, "wall_s": wall, "fps": played / wall if wall else 0.0,
        "requested_fps": 30, "frames_computed_meanwhile": computed,
        "frames_composed": getattr(s.drawer, "composed", 0) - composed0,
        "pipeline_wall_ms_per_frame": 1e3 * (w.busy_s - busy0) / max(computed, 1),
        "worker_cpu_ms_per_frame": 1e3 * (w.busy_cpu_s - wcpu0) / max(computed, 1),
        "prepare_cpu_ms_per_frame": 1e3 * (getattr(w, "prepare_cpu_s", 0.0) - pcpu0) / max(computed, 1),
        "server_cpu_ms_per_played_frame": server, "threads_cpu_ms_per_played_frame": threads,
        "drawing_cpu_ms_per_played_frame": draw,
        "browser_cpu_ms_per_played_frame": browser_ms,
        "browser_cpu_ms_by_process": {k: 1e3 * (v - bk0.get(k, 0.0)) / per for k, v in bk1.items()}, "total_cpu_ms_per_played_frame": total,
        "capacity_fps_2_idle_cores": 1e3 * CORES / total if total else 0.0,
        "capacity_fps_studio_alone": 1e3 * CORES / server if server else 0.0,
        "serial_bound_fps": 1e3 / busiest if busiest else 0.0,
        "problems": problems, "load_average": os.getloadavg()[0],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", default=None, help="sequence folder (default: the built-in demo)")
    ap.add_argument("--steps", type=int, default=40, help="frame steps to time (default 40)")
    ap.add_argument("--play-frames", type=int, default=None, help="frames to play (default: the whole sequence)")
    ap.add_argument("--json", default=None, help="write the numbers to this JSON file")
    ap.add_argument("--perception", default="gt,auto",
                    help="comma-separated perceptions to play with, each of auto|net|gt|gt-noisy (default gt,auto: "
                         "the oracle, then the shipped network if present)")
    ap.add_argument("--no-parts", action="store_true", help="skip the CPU-budget-by-part microbenchmark")
    ap.add_argument("--plays", type=int, default=3,
                    help="live playbacks per perception (default 3); the one with the median frames/s is reported "
                         "in full, the frames/s of all of them beside it")
    ap.add_argument("--ahead", type=int, default=None,
                    help="frames the worker prepares ahead, each in its own thread (default: the studio's own, "
                         "PipelineWorker.ahead); for experiments")
    args = ap.parse_args(argv)

    from linemark_studio.app import DEFAULT_RUNS, StudioApp
    from linemark_studio.headless import Browser, wait_until
    from linemark_studio.runner import resolve_perception
    from linemark_studio.source import SequenceSource, demo_sequence_path

    perceptions = list(dict.fromkeys(resolve_perception(p.strip()) for p in args.perception.split(",") if p.strip()))
    seq = Path(args.seq) if args.seq else demo_sequence_path()
    src = SequenceSource.open(seq)
    n = len(src)
    labels = tempfile.mkdtemp(prefix="bench-studio-labels-")
    runs = {k: replace(v, perception=perceptions[0]) for k, v in DEFAULT_RUNS.items()}
    out: dict = {"sequence": src.name, "frames": n, "image_size": list(src.image_size), "perceptions": perceptions,
                 "load_average_start": os.getloadavg()[0], "cpu_count": os.cpu_count(),
                 "machine_probe_start": machine_probe.probe()}
    if not args.no_parts:
        out["parts_cpu_ms"] = parts_budget(src, perceptions[-1])
    app = StudioApp(src, annotations_root=labels, roots=[seq], port=0, runs=runs)
    if args.ahead is not None:
        app.worker.ahead = args.ahead
    out["worker_ahead"] = app.worker.ahead
    browser = Browser()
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
        # ---- 2. live playback with the pipeline running (cache invalidated), per perception
        base = app.worker.params("A")
        play_n = min(args.play_frames or n, n)
        out["playback_live"] = {}
        for p in perceptions:
            plays = sorted((playback(app, s, p, play_n, base.sigma_threshold) for _ in range(max(args.plays, 1))),
                           key=lambda r: r["fps"])
            med = plays[len(plays) // 2]
            med["fps_all_plays"] = [r["fps"] for r in plays]
            med["problems"] = [m for r in plays for m in r["problems"]]
            out["playback_live"][p] = med
        app.post_params("A", perception=base.perception, sigma_threshold=base.sigma_threshold)
    except AssertionError:  # a wait timed out: show where every thread is
        import faulthandler

        faulthandler.dump_traceback(all_threads=True)
        raise
    finally:
        browser.close()
        app.stop()
    out["machine_probe_end"] = machine_probe.probe()

    st = out["step_cached"]
    print(f"sequence {out['sequence']}: {n} frames at {out['image_size'][0]}x{out['image_size'][1]}; "
          f"{out['cpu_count']} CPUs, load average {out['load_average_start']:.1f} at the start")
    print(f"{machine_probe.describe(out['machine_probe_start'])} at the start, "
          f"{machine_probe.describe(out['machine_probe_end'])} at the end")
    print(f"frame step, cached results (server, intent -> flushed views): median {st['median_ms']:.1f} ms, "
          f"p95 {st['p95_ms']:.1f} ms, max {st['max_ms']:.1f} ms over {st['n']} steps  [target <= 100 ms]")
    c = out["step_cached_cpu"]
    print(f"  of which CPU time of the session thread: median {c['median_ms']:.1f} ms, p95 {c['p95_ms']:.1f} ms")
    for p, pl in out["playback_live"].items():
        print(f"live playback, perception {p}: {pl['fps']:.1f} frames/s wall (the median of "
              f"{len(pl['fps_all_plays'])} plays: {', '.join(f'{v:.1f}' for v in pl['fps_all_plays'])}) over "
              f"{pl['frames_played']} frames ({pl['wall_s']:.1f} s, load average {pl['load_average']:.1f})  "
              f"[target >= 10 frames/s]")
        th = ", ".join(f"{k} {v:.1f}" for k, v in pl["threads_cpu_ms_per_played_frame"].items())
        br = pl["browser_cpu_ms_per_played_frame"]
        print(f"  CPU per played frame: studio {pl['server_cpu_ms_per_played_frame']:.1f} ms ({th})"
              + (f" + browser {br:.1f} ms (" + ", ".join(f"{k} {v:.1f}" for k, v in
                                                    pl["browser_cpu_ms_by_process"].items()) + ")" if br is not None else "")
              + f" = {pl['total_cpu_ms_per_played_frame']:.1f} ms")
        d = pl["drawing_cpu_ms_per_played_frame"]
        print(f"  drawing (session thread): compose {d['compose']:.1f}, encode + upload {d['upload']:.1f}, "
              f"GUI {d['panels']:.1f}, flush {d['flush']:.1f} ms; pipeline wall {pl['pipeline_wall_ms_per_frame']:.1f} ms/frame "
              f"in the worker (prepared ahead: {pl['prepare_cpu_ms_per_frame']:.1f} ms CPU in the prepare thread)")
        print(f"  capacity on {CORES} otherwise idle cores: {pl['capacity_fps_2_idle_cores']:.1f} frames/s with the "
              f"browser's CPU as measured (pessimistic: it redraws continuously while playing and takes what is "
              f"left), {pl['capacity_fps_studio_alone']:.1f} frames/s for the studio alone; serial bound "
              f"{pl['serial_bound_fps']:.1f} frames/s")
        for msg in pl["problems"]:
            print(f"  PROBLEM: {msg}")
    if "parts_cpu_ms" in out:
        parts = ", ".join(f"{k} {v:.1f}" for k, v in out["parts_cpu_ms"].items())
        print(f"CPU ms per frame by part (perception {perceptions[-1]}, one part at a time): {parts}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    last = out["playback_live"][perceptions[-1]]
    ok = st["p95_ms"] <= 100.0 and last["fps"] >= 10.0 and not any(pl["problems"] for pl in out["playback_live"].values())
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

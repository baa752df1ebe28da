"""Soak test of ``linemark run`` (not in CI): a long generated sequence through the sharded run.

Starts ``linemark run SEQ --out OUT`` as a child process and, every ``--every`` frames written, prints
frames/s and the resident memory of the driver and of the whole process tree (driver, fork server,
pool workers). Passes when the run exits 0, every frame was written (none dropped or skipped) and the
tree's resident memory grew by at most ``--max-growth-mb`` after the first ``--every`` frames.

    python benchmarks/soak_run.py                      # 5,000 frames, generated once into a temp cache
    python benchmarks/soak_run.py --seq SEQ --kill-worker-at 1500    # also SIGKILL a worker mid-run

The sequence is generated on first use (256x192 images, default BEV; about 15 min on 2 cores) into
``$TMPDIR/linemark_soak_<frames>`` and reused afterwards.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def descendants(pid: int) -> list[int]:
    """All live descendant pids of ``pid`` (via /proc/<pid>/task/*/children)."""
    out, stack = [], [pid]
    while stack:
        p = stack.pop()
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except FileNotFoundError:
            continue
        for t in tasks:
            try:
                kids = [int(x) for x in Path(f"/proc/{p}/task/{t}/children").read_text().split()]
            except (FileNotFoundError, ProcessLookupError):
                continue
            out += kids
            stack += kids
    return out


def children(pid: int) -> list[int]:
    out = []
    try:
        for t in os.listdir(f"/proc/{pid}/task"):
            try:
                out += [int(x) for x in Path(f"/proc/{pid}/task/{t}/children").read_text().split()]
            except (FileNotFoundError, ProcessLookupError):
                pass
    except FileNotFoundError:
        pass
    return out


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0.0


def count_frames(frames_dir: Path) -> int:
    try:
        with os.scandir(frames_dir) as it:
            return sum(1 for e in it if e.name.endswith(".json"))
    except FileNotFoundError:
        return 0


def ensure_sequence(seq: Path | None, frames: int) -> Path:
    if seq is not None:
        return seq
    path = Path(tempfile.gettempdir()) / f"linemark_soak_{frames}"
    if (path / "sequence.json").is_file():
        return path
    from linemark.data.synth import generate_sequence

    print(f"generating {frames} frames into {path} (once) ...", flush=True)
    return generate_sequence(path, frames, seed=7, preset="default", image_size=(256, 192), progress=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", type=Path, default=None, help="sequence folder (default: generate one)")
    ap.add_argument("--frames", type=int, default=5000, help="frames of the generated sequence (default 5000)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: a temp folder, removed)")
    ap.add_argument("--executor", default="local", choices=("local", "ray", "serial"))
    ap.add_argument("--perception", default="gt-noisy", choices=("gt", "gt-noisy", "net"))
    ap.add_argument("--every", type=int, default=500, help="print a line every N frames (default 500)")
    ap.add_argument("--max-growth-mb", type=float, default=50.0, help="allowed RSS growth after the first interval")
    ap.add_argument("--kill-worker-at", type=int, default=None, metavar="N",
                    help="SIGKILL one pool worker once N frames are written (local executor)")
    ap.add_argument("--json", type=Path, default=None, help="also write the measurements as JSON")
    args = ap.parse_args()

    seq = ensure_sequence(args.seq, args.frames)
    from linemark.data.sequence import Sequence
    n = len(Sequence.open(seq, check_files=False))
    out = args.out or Path(tempfile.mkdtemp(prefix="linemark_soak_out_"))
    cmd = [sys.executable, "-m", "linemark.cli", "run", str(seq), "--out", str(out), "--perception", args.perception,
           "--executor", args.executor, "--no-progress"]
    print(" ".join(cmd), flush=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rows, next_mark, killed = [], args.every, None
    last_t, last_n, peak_tree = t0, 0, 0.0
    print(f"{'frames':>7s} {'t_s':>7s} {'fps':>7s} {'fps_int':>7s} {'driver_MB':>9s} {'tree_MB':>8s} {'procs':>5s}", flush=True)
    while True:
        done = proc.poll() is not None
        kids = descendants(proc.pid)
        tree = rss_mb(proc.pid) + sum(rss_mb(k) for k in kids)
        peak_tree = max(peak_tree, tree)
        k = count_frames(out / "frames")
        if args.kill_worker_at is not None and killed is None and k >= args.kill_worker_at:
            direct = set(children(proc.pid))
            workers = [p for p in kids if p not in direct]   # pool workers are children of the fork server
            if workers:
                killed = workers[0]
                os.kill(killed, signal.SIGKILL)
                print(f"  -- SIGKILL worker pid {killed} at {k} frames", flush=True)
        marks = list(range(next_mark, k + 1, args.every))
        if done and k == n and (not rows or rows[-1]["frames"] < n) and (not marks or marks[-1] < n):
            marks.append(n)
        for mark in marks:
            t = time.perf_counter()
            row = {"frames": mark, "t_s": round(t - t0, 2), "fps": round(mark / (t - t0), 2),
                   "fps_interval": round((mark - last_n) / max(t - last_t, 1e-9), 2),
                   "driver_rss_mb": round(rss_mb(proc.pid), 1), "tree_rss_mb": round(tree, 1), "procs": 1 + len(kids)}
            rows.append(row)
            print(f"{row['frames']:7d} {row['t_s']:7.1f} {row['fps']:7.2f} {row['fps_interval']:7.2f} "
                  f"{row['driver_rss_mb']:9.1f} {row['tree_rss_mb']:8.1f} {row['procs']:5d}", flush=True)
            last_t, last_n = t, mark
            next_mark = mark + args.every
        if done:
            break
        time.sleep(0.2)
    log = proc.stdout.read() if proc.stdout else ""
    wall = time.perf_counter() - t0
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else {}
    written = count_frames(out / "frames")
    base = rows[0]["tree_rss_mb"] if rows else 0.0
    growth = max((r["tree_rss_mb"] for r in rows), default=0.0) - base
    dgrowth = max((r["driver_rss_mb"] for r in rows), default=0.0) - (rows[0]["driver_rss_mb"] if rows else 0.0)
    ok = proc.returncode == 0 and written == n and summary.get("frames") == n and not summary.get("skipped") \
        and growth <= args.max_growth_mb
    result = {"sequence": str(seq), "frames": n, "written": written, "summary_frames": summary.get("frames"),
              "skipped": len(summary.get("skipped", [])), "returncode": proc.returncode, "wall_s": round(wall, 1),
              "fps": round(n / wall, 2), "rss_growth_after_first_mb": round(growth, 1),
              "driver_rss_growth_after_first_mb": round(dgrowth, 1), "peak_tree_rss_mb": round(peak_tree, 1),
              "killed_worker": killed, "executor": args.executor, "perception": args.perception, "pass": ok,
              "rows": rows}
    print(log.strip().splitlines()[-3:] if log.strip() else "(no output)")
    print(f"{'PASS' if ok else 'FAIL'}: {written}/{n} frames written, skipped {result['skipped']}, exit {proc.returncode}, "
          f"{result['fps']} frames/s overall, tree RSS growth after the first {args.every} frames "
          f"{growth:.1f} MB (limit {args.max_growth_mb:.0f}), driver {dgrowth:.1f} MB, peak {peak_tree:.0f} MB")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    if args.out is None:
        shutil.rmtree(out, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

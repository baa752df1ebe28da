"""Frames/s of ``linemark eval`` with ``--executor serial``, ``local`` and ``ray``, side by side in one run.

Each executor runs the same command line as a fresh process (so Ray's cluster start and the pool's
start-up are paid, as a user pays them); the table shows the end-to-end wall time and frames/s, and
the frames/s of the sharded part alone (what the command prints, without process start and imports).
All three reports must be identical apart from the measured stage times; the script checks it.

    python benchmarks/bench_eval_executors.py                     # 4 generated sequences x 100 frames
    python benchmarks/bench_eval_executors.py --seqs SEQ1 SEQ2 ...

Generated sequences are cached in ``$TMPDIR/linemark_bench_eval`` (128x96 images, default BEV).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def ensure_sequences(count: int, frames: int) -> list[Path]:
    root = Path(tempfile.gettempdir()) / "linemark_bench_eval"
    paths = [root / f"default_s{100 + k}" for k in range(count)]
    if all((p / "sequence.json").is_file() for p in paths):
        return paths
    from linemark.scale.batch import generate_sequences
    from linemark.scale.executor import LocalExecutor

    print(f"generating {count} x {frames} frames into {root} (once) ...", flush=True)
    with LocalExecutor() as ex:
        res, _ = generate_sequences(root, count, 100, "default", (128, 96), None, executor=ex, frames=frames,
                                    force=True)
    if res.failed:
        raise SystemExit("\n".join(res.failed))
    return paths


def strip(d: dict) -> dict:
    return {k: v for k, v in d.items() if k != "stage_ms_mean"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seqs", type=Path, nargs="*", default=None, help="sequences (default: generate --count)")
    ap.add_argument("--count", type=int, default=4, help="generated sequences (default 4)")
    ap.add_argument("--frames", type=int, default=100, help="frames per generated sequence (default 100)")
    ap.add_argument("--perception", default="gt-noisy", choices=("gt", "gt-noisy", "net"))
    ap.add_argument("--executors", nargs="+", default=["serial", "local", "ray"])
    ap.add_argument("--shard-frames", type=int, default=50, help="frames per shard (default 50)")
    ap.add_argument("--json", type=Path, default=None, help="also write the table as JSON")
    ap.add_argument("--no-snapshot", action="store_true",
                    help="run the working tree's code as it is at each run (default: copy the linemark package "
                         "once and run all executors on that copy, so edits during the benchmark cannot skew it)")
    args = ap.parse_args()

    seqs = args.seqs or ensure_sequences(args.count, args.frames)
    rows, reports = [], {}
    tmp = Path(tempfile.mkdtemp(prefix="linemark_bench_eval_out_"))
    env = dict(os.environ)
    if not args.no_snapshot:
        import linemark
        shutil.copytree(Path(linemark.__file__).parent, tmp / "code" / "linemark",
                        ignore=shutil.ignore_patterns("__pycache__"))
        env["PYTHONPATH"] = os.pathsep.join([str(tmp / "code"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    for ex in args.executors:
        out = tmp / f"{ex}.json"
        cmd = [sys.executable, "-m", "linemark.cli", "eval", *map(str, seqs), "--perception", args.perception,
               "--executor", ex, "--shard-frames", str(args.shard_frames), "--no-progress", "--json", str(out)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            print(proc.stdout[-2000:], proc.stderr[-2000:])
            raise SystemExit(f"{ex}: exit {proc.returncode}")
        d = json.loads(out.read_text())
        reports[ex] = strip(d)
        m = re.search(r"frames in ([0-9.]+) s \(([0-9.]+) frames/s\)", proc.stdout)
        rows.append({"executor": ex, "frames": d["frames"], "wall_s": round(wall, 2),
                     "fps_end_to_end": round(d["frames"] / wall, 2),
                     "fps_sharded_part": float(m.group(2)) if m else None,
                     "sharded_part_s": float(m.group(1)) if m else None})
    same = all(r == reports[args.executors[0]] for r in reports.values())
    print(f"eval of {len(seqs)} sequence(s), perception {args.perception}, shard {args.shard_frames} frames")
    print(f"{'executor':8s} {'frames':>6s} {'wall_s':>8s} {'fps':>7s} {'fps(sharded part)':>18s}")
    for r in rows:
        sp = "-" if r["fps_sharded_part"] is None else f"{r['fps_sharded_part']:.2f} ({r['sharded_part_s']:.1f} s)"
        print(f"{r['executor']:8s} {r['frames']:6d} {r['wall_s']:8.2f} {r['fps_end_to_end']:7.2f} {sp:>18s}")
    print(f"reports identical apart from stage times: {same}")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "identical": same}, indent=1))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

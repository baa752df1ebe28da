"""Two evaluations of the same frames compared, with how much of the difference the frames' own variation explains.

    python -m linemark.eval.compare A.json B.json [A2.json B2.json ...] [--raw] [--block 40] [--draws 2000]
        [--level 0.9] [--json FILE]

Each argument pair is two ``linemark eval --json`` files of the same sequences (for example the shipped settings
and a ``--set`` candidate). Several pairs are pooled: their per-frame counts are put one after the other, as
``linemark eval`` pools several sequences. Per landmark type it prints FD / MD % of A and of B, the difference
B - A in points and its interval under a paired block bootstrap (``linemark/eval/bootstrap.py``: the same blocks
of consecutive frames resampled for both), and whether the interval excludes 0 ("lower", "higher") or not
("within noise"). The filtered lines by default (the eval's primary figures), ``--raw`` the raw fits.
Exit status 2 with a one-line error when a file is unreadable, has no per-frame counts (written before session 34)
or the two runs scored different frames.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from linemark.errors import LineMarkError
from linemark.eval.bootstrap import BLOCK_FRAMES, DRAWS, LEVEL, TYPES, paired_difference, verdict
from linemark.fileio import atomic_write_text


def read_counts(path: str | Path, which: str) -> tuple[list[str], list[list[int]]]:
    """(sequence names, per-frame count rows of ``which`` ('filtered' or 'raw')) of one eval JSON."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise LineMarkError(f"{p}: cannot read an eval JSON ({e.__class__.__name__}: {e})") from None
    fc = d.get("frame_counts") if isinstance(d, dict) else None
    if not isinstance(fc, dict):
        raise LineMarkError(f"{p}: no field 'frame_counts' (written by linemark eval --json since session 34)")
    if which not in fc:
        raise LineMarkError(f"{p}: field 'frame_counts.{which}' is missing (a --no-filter run has only 'raw')")
    return list(d.get("sequences", [])), fc[which]


def pooled(paths: list[str], which: str) -> tuple[list[list[str]], list[list[int]]]:
    """The rows of several runs one after another (frames offset past each run's last), and their sequences."""
    names, rows, offset = [], [], 0
    for p in paths:
        seqs, r = read_counts(p, which)
        names.append(seqs)
        rows += [[f + offset, *rest] for f, *rest in r]
        offset += max((f for f, *_ in r), default=-1) + 1
    return names, rows


def _fmt(x, w=6, signed=False) -> str:
    return f"{'-':>{w}s}" if x is None else (f"{x:+{w}.1f}" if signed else f"{x:{w}.1f}")


def format_comparison(res: dict, level: float) -> str:
    out = [f"  {'type':17s} {'rate':4s} {'A':>6s} {'B':>6s} {'B-A':>6s}  {100 * level:.0f} % interval of B-A"]
    for t in TYPES:
        for name, label in (("fd_pct", "FD"), ("md_pct", "MD")):
            r = res[t][name]
            if r["a"] is None and r["b"] is None:
                continue
            iv = r["interval"]
            ivs = "-" if iv is None else f"[{iv[0]:+.1f}, {iv[1]:+.1f}]"
            out.append(f"  {t:17s} {label:4s} {_fmt(r['a'])} {_fmt(r['b'])} {_fmt(r['diff'], signed=True)}  "
                       f"{ivs:16s} {verdict(iv)}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m linemark.eval.compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="+", metavar="A.json B.json", help="pairs of linemark eval --json files: A then B")
    ap.add_argument("--raw", action="store_true", help="compare the raw fits instead of the filtered lines")
    ap.add_argument("--block", type=int, default=BLOCK_FRAMES, help=f"frames per bootstrap block (default {BLOCK_FRAMES})")
    ap.add_argument("--draws", type=int, default=DRAWS, help=f"bootstrap draws (default {DRAWS})")
    ap.add_argument("--level", type=float, default=LEVEL, help=f"interval level (default {LEVEL})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, metavar="FILE", help="write the comparison here")
    a = ap.parse_args(argv)
    try:
        if len(a.files) % 2:
            raise LineMarkError(f"expected pairs of files (A B [A2 B2 ...]), got {len(a.files)}")
        if a.block < 1 or a.draws < 1 or not 0 < a.level < 1:
            raise LineMarkError("--block and --draws must be >= 1 and --level in (0, 1)")
        which = "raw" if a.raw else "filtered"
        names_a, rows_a = pooled(a.files[0::2], which)
        names_b, rows_b = pooled(a.files[1::2], which)
        for fa, fb, na, nb in zip(a.files[0::2], a.files[1::2], names_a, names_b, strict=True):
            if na != nb:
                raise LineMarkError(f"{fb}: field 'sequences' is {nb}, but {fa} has {na}: a pair must score the same sequences")
        try:
            res = paired_difference(rows_a, rows_b, a.block, a.draws, a.level, a.seed)
        except ValueError as e:
            raise LineMarkError(f"{' '.join(a.files)}: {e}") from None
    except LineMarkError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{len(a.files) // 2} pair(s), {len(rows_a)} frames, {which} lines; paired block bootstrap "
          f"({a.block}-frame blocks, {a.draws} draws)")
    print(format_comparison(res, a.level))
    if a.json:
        atomic_write_text(Path(a.json), json.dumps({"a": a.files[0::2], "b": a.files[1::2], "lines": which,
                                                    "block_frames": a.block, "draws": a.draws, "level": a.level,
                                                    "types": res}, indent=1))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

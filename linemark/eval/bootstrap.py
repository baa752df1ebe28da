"""How sure a line FD / MD figure is: a block bootstrap over the scored frames, alone and paired.

A sequence's lines are not independent samples: a boundary line drawn through the wrong car stays wrong for as
long as that car is in view, and a missed painted line is missed for tens of frames (the raw errors' lag-1
autocorrelation is 0.3-0.5, ``docs/evaluation.md``, session 20). So the frames are resampled in *blocks* of
``block_frames`` consecutive frames (default 40: 4 s at 10 frames/s, about as long as a parked car stays beside
the ego): each draw takes as many blocks as the run has, with replacement, adds their counts and recomputes

    FD % = 100 x false detections / detections,   MD % = 100 x missed / ground-truth lines

per landmark type. The interval is the draws' central ``level`` share (percentiles). Paired: two runs of the
same frames (two configurations, the same sequences) are resampled with the *same* blocks, and the interval is
that of the difference B - A; when it excludes 0 the difference is larger than the frames' own variation.

The input is a scorer's per-frame counts (:attr:`linemark.eval.metrics.LineScorer.frame_counts`: rows of the frame
and, per type in ``LandmarkType`` order, detections, false detections, ground-truth lines, missed), as the eval
JSON's ``frame_counts`` keeps them. Blocks are ``frame // block_frames``; merged sequences are offset by at least
their length (``linemark.eval.report.merge``), so a block spans at most two sequences' ends.
"""

from __future__ import annotations

import numpy as np

from linemark.landmarks import LandmarkType

BLOCK_FRAMES = 40
DRAWS = 2000
LEVEL = 0.90
TYPES = [t.slug for t in LandmarkType]


def counts_array(rows) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame count rows (F, 1 + 4 T) -> (frames (F,) int64, counts (F, T, 4) int64: detections, false, gt
    lines, missed). ValueError on rows of another width."""
    a = np.asarray(rows, np.int64)
    if a.size == 0:
        return np.zeros(0, np.int64), np.zeros((0, len(TYPES), 4), np.int64)
    if a.ndim != 2 or a.shape[1] != 1 + 4 * len(TYPES):
        raise ValueError(f"frame count rows of width {a.shape[-1] if a.ndim else 0}, expected {1 + 4 * len(TYPES)}")
    return a[:, 0], a[:, 1:].reshape(len(a), len(TYPES), 4)


def _block_sums(frames: np.ndarray, counts: np.ndarray, block_frames: int) -> np.ndarray:
    """(B, T, 4) the counts added per block of ``block_frames`` consecutive frame indices."""
    if block_frames < 1:
        raise ValueError(f"block_frames must be >= 1, got {block_frames}")
    _, inv = np.unique(frames // block_frames, return_inverse=True)
    out = np.zeros((inv.max() + 1 if len(inv) else 0, *counts.shape[1:]), np.int64)
    np.add.at(out, inv, counts)
    return out


def _rates(sums: np.ndarray) -> np.ndarray:
    """(..., T, 4) counts -> (..., T, 2) FD %, MD % (NaN where the denominator is 0)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        fd = 100.0 * sums[..., 1] / sums[..., 0]
        md = 100.0 * sums[..., 3] / sums[..., 2]
    return np.stack([np.where(sums[..., 0] > 0, fd, np.nan), np.where(sums[..., 2] > 0, md, np.nan)], axis=-1)


def _draws(n_blocks: int, draws: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n_blocks, size=(draws, n_blocks))


def _interval(v: np.ndarray, level: float) -> list[float] | None:
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return None
    lo, hi = np.percentile(v, [50 * (1 - level), 50 * (1 + level)])
    return [round(float(lo), 4), round(float(hi), 4)]


def rate_intervals(rows, block_frames: int = BLOCK_FRAMES, draws: int = DRAWS, level: float = LEVEL,
                   seed: int = 0) -> dict[str, dict[str, list[float] | None]]:
    """Per type slug: ``{"fd_pct": [lo, hi], "md_pct": [lo, hi]}`` (None where no draw has a denominator) of one
    run's per-frame count ``rows``."""
    frames, counts = counts_array(rows)
    sums = _block_sums(frames, counts, block_frames)
    if len(sums) == 0:
        return {t: {"fd_pct": None, "md_pct": None} for t in TYPES}
    r = _rates(sums[_draws(len(sums), draws, seed)].sum(axis=1))            # (D, T, 2)
    return {t: {"fd_pct": _interval(r[:, k, 0], level), "md_pct": _interval(r[:, k, 1], level)}
            for k, t in enumerate(TYPES)}


def paired_difference(rows_a, rows_b, block_frames: int = BLOCK_FRAMES, draws: int = DRAWS, level: float = LEVEL,
                      seed: int = 0) -> dict[str, dict[str, dict]]:
    """Run B against run A of the same frames: per type slug and rate (``fd_pct``, ``md_pct``) ``{"a", "b",
    "diff", "interval"}`` (B - A in points, its interval under the same resampled blocks; None without a
    denominator). ValueError when the two runs did not score the same frames."""
    fa, ca = counts_array(rows_a)
    fb, cb = counts_array(rows_b)
    if not np.array_equal(fa, fb):
        raise ValueError(f"the two runs scored different frames ({len(fa)} and {len(fb)}): a paired comparison "
                         "needs the same sequences and frames")
    sa, sb = _block_sums(fa, ca, block_frames), _block_sums(fb, cb, block_frames)
    ra, rb = _rates(ca.sum(axis=0)), _rates(cb.sum(axis=0))                   # (T, 2)
    idx = _draws(len(sa), draws, seed) if len(sa) else np.zeros((0, 0), np.int64)
    d = _rates(sb[idx].sum(axis=1)) - _rates(sa[idx].sum(axis=1))           # (D, T, 2); no draws without frames
    out = {}
    for k, t in enumerate(TYPES):
        out[t] = {}
        for j, name in enumerate(("fd_pct", "md_pct")):
            a, b = ra[k, j], rb[k, j]
            ok = np.isfinite(a) and np.isfinite(b)
            out[t][name] = {"a": float(a) if np.isfinite(a) else None, "b": float(b) if np.isfinite(b) else None,
                            "diff": round(float(b - a), 4) if ok else None,
                            "interval": _interval(d[:, k, j], level) if ok else None}
    return out


def verdict(interval: list[float] | None) -> str:
    """'lower' / 'higher' when the difference's interval excludes 0, else 'within noise' (or 'n/a')."""
    if interval is None:
        return "n/a"
    lo, hi = interval
    return "lower" if hi < 0 else "higher" if lo > 0 else "within noise"


def p95_reduction_interval(frames, raw, filtered, block_frames: int = BLOCK_FRAMES, draws: int = DRAWS,
                           level: float = LEVEL, seed: int = 0) -> dict[str, list[float] | None]:
    """The interval of MS3's figure, 100 x (raw p95 - filtered p95) / raw p95 of dC0 and dC1, over common pairs:
    ``frames`` (N,) each pair's frame, ``raw`` / ``filtered`` (N, 2) its dC0, dC1 without and with filtering. The
    pairs are resampled by their frames' blocks, the same blocks for both sides (a paired bootstrap)."""
    fr = np.asarray(frames, np.int64).reshape(-1)
    ra, rb = np.asarray(raw, np.float64).reshape(-1, 2), np.asarray(filtered, np.float64).reshape(-1, 2)
    if len(fr) < 2:
        return {"dC0": None, "dC1": None}
    _, blk = np.unique(fr // block_frames, return_inverse=True)
    n_blocks = int(blk.max()) + 1
    order = np.argsort(blk, kind="stable")
    ra, rb, blk = ra[order], rb[order], blk[order]
    starts = np.searchsorted(blk, np.arange(n_blocks + 1))
    out = np.full((draws, 2), np.nan)
    for k, pick in enumerate(_draws(n_blocks, draws, seed)):
        idx = np.concatenate([np.arange(starts[b], starts[b + 1]) for b in pick])
        p_raw = np.percentile(ra[idx], 95, axis=0)
        p_filt = np.percentile(rb[idx], 95, axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[k] = np.where(p_raw > 0, 100.0 * (p_raw - p_filt) / p_raw, np.nan)
    return {"dC0": _interval(out[:, 0], level), "dC1": _interval(out[:, 1], level)}

"""Slope / intercept error curves with and without filtering (the paper's Fig. 11, §4.4.4).

Numbers: mean, 95th percentile and max of dC0 (slope, px/px) and dC1 (intercept, BEV px) over all
matched (frame, ground-truth line) pairs; plot: the per-frame mean over the matched lines.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from linemark.fileio import atomic_write_bytes


def error_stats(values: np.ndarray) -> dict[str, float | None]:
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)), "max": float(v.max()), "n": int(len(v))}


def per_frame_mean(errors: np.ndarray, column: int, n_frames: int) -> np.ndarray:
    """(E, 5) error rows -> (n_frames,) mean of ``column`` per frame (NaN where no matched line)."""
    out = np.full(n_frames, np.nan)
    if len(errors):
        f = errors[:, 0].astype(int)
        s = np.bincount(f, errors[:, column], minlength=n_frames)[:n_frames]
        c = np.bincount(f, minlength=n_frames)[:n_frames]
        out = np.where(c > 0, s / np.maximum(c, 1), np.nan)
    return out


def plot_curves(path: str | Path, curves: dict[str, np.ndarray], title: str = "") -> None:
    """Write a PNG with dC0 and dC1 per frame for each run: ``curves`` = {label: (E, 5) error rows}."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    n = int(max((e[:, 0].max() for e in curves.values() if len(e)), default=0)) + 1
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for label, e in curves.items():
        for ax, col, name in ((axes[0], 3, "dC0 slope error (px/px)"), (axes[1], 4, "dC1 intercept error (px)")):
            st = error_stats(e[:, col] if len(e) else np.zeros(0))
            lab = f"{label} (p95 {st['p95']:.3g})" if st["p95"] is not None else label
            ax.plot(np.arange(n), per_frame_mean(e, col, n), lw=0.9, label=lab)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("frame")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())

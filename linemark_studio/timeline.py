"""The timeline panel (frame slider, play/pause at a chosen fps, step, jump) and the pure
"jump to the next / worst frame by ..." search over the cached per-frame results.

Keys (viser commands): N / P (or PageDown / PageUp) = next / previous frame, space = play/pause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CRITERIA = ("sigma", "GT error", "rejected")


def frame_scores(criterion: str, sigma: np.ndarray, gt_error: np.ndarray, rejected: np.ndarray) -> np.ndarray:
    """(N,) score per frame for ``criterion`` (higher = worse); NaN where unknown."""
    if criterion == "sigma":
        return np.asarray(sigma, float)
    if criterion == "GT error":
        return np.asarray(gt_error, float)
    if criterion == "rejected":
        return np.asarray(rejected, float)
    raise ValueError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}")


def worst_frame(scores: np.ndarray) -> int | None:
    """Index of the largest finite score (None if none)."""
    s = np.asarray(scores, float)
    ok = np.isfinite(s)
    if not ok.any():
        return None
    return int(np.nanargmax(np.where(ok, s, -np.inf)))


def next_flagged_frame(scores: np.ndarray, current: int, threshold: float) -> int | None:
    """The first frame after ``current`` (wrapping) whose score exceeds ``threshold``."""
    s = np.asarray(scores, float)
    n = len(s)
    for k in range(1, n + 1):
        j = (current + k) % n
        if np.isfinite(s[j]) and s[j] > threshold:
            return j
    return None


@dataclass
class TimelinePanel:
    slider: object
    prev: object
    play: object
    next: object
    fps: object
    criterion: object
    threshold: object
    next_flagged: object
    worst: object
    status: object


def make_timeline(gui, num_frames: int, order: float = 0.0) -> TimelinePanel:
    """Build the timeline widgets in ``gui`` (a client's GuiApi); the caller wires the callbacks."""
    with gui.add_folder("Timeline", order=order):
        slider = gui.add_slider("Frame", min=0, max=max(num_frames - 1, 1), step=1, initial_value=0,
                                disabled=num_frames <= 1)
        btns = gui.add_button_group("Step", options=("◀ Prev", "▶ Play", "Next ▶"))
        fps = gui.add_slider("Play fps", min=1, max=30, step=1, initial_value=10)
        criterion = gui.add_dropdown("Jump by", CRITERIA, initial_value="sigma")
        threshold = gui.add_number("Above", initial_value=1.0, step=0.1,
                                   hint="next frame whose score exceeds this (sigma / GT error px / rejected count)")
        jumps = gui.add_button_group("Jump", options=("Next flagged", "Worst"))
        status = gui.add_markdown("")
    return TimelinePanel(slider, btns, btns, btns, fps, criterion, threshold, jumps, jumps, status)


def shown_rate(times_s: list[float], now_s: float, window_s: float = 2.0) -> float | None:
    """Frames per second from the times (s, ascending) at which frames were shown: over those within
    ``window_s`` before ``now_s``; None with fewer than 3 of them (too few to say)."""
    recent = [t for t in times_s if 0.0 <= now_s - t <= window_s]
    if len(recent) < 3 or recent[-1] <= recent[0]:
        return None
    return (len(recent) - 1) / (recent[-1] - recent[0])

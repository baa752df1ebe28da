"""Per-class calibration of the segmentation's argmax (torch-free), fitted on seeds of its own.

The network's softmax paints the thin line classes a little too wide at their edges and calls some lane
paint parking (``docs/model_card.md``). A weight per class before the argmax corrects both without
touching the probabilities::

    labels[y, x] = argmax_c  w_c * p_c[y, x]        (w_background = 1)

The weights are fitted by coordinate descent over :data:`WEIGHT_GRID` to maximise the mean IoU of the line
classes, pooled over the calibration frames: seeds :data:`~linemark.net.data_plan.CALIB_SEED_BASE` and up,
which no training, validation or test set uses, so the test numbers stay held out. They are stored in the
model's sidecar (``"calibration"``, tied to the ONNX file by its SHA-256) and the runtime applies them;
``linemark calibrate`` fits and writes them.

Fitting is exact and fast: a pixel whose winning probability beats every other class by more than the
largest weight ratio the grid allows cannot change class under any candidate, so its confusion is counted
once; only the remaining pixels (about an eighth on the shipped model, at the lines' edges) are re-scored
per candidate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from linemark.errors import ModelError
from linemark.net.metrics import confusion_iou

WEIGHT_GRID: tuple[float, ...] = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0, 1.2, 1.4, 1.7,
                                  2.0, 2.5, 3.0, 4.0, 5.0)
ROUNDS = 3  # coordinate-descent sweeps over the line classes (the fit settles in two on the shipped model)


@dataclass(frozen=True)
class ClassCalibration:
    """Weights of the classes (background, parking, lane, median) before the argmax, and what they were
    fitted on. ``iou_before`` / ``iou_after``: the line classes' IoU on the calibration frames, pooled."""

    class_weights: tuple[float, ...]
    onnx_sha256: str = ""
    fitted_on: dict[str, Any] = field(default_factory=dict)
    iou_before: tuple[float, ...] = ()
    iou_after: tuple[float, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"class_weights": [float(w) for w in self.class_weights], "onnx_sha256": self.onnx_sha256,
                "rule": "labels = argmax_c(class_weights[c] * p_c); probabilities unchanged",
                "fitted_on": self.fitted_on, "iou_before": [_json_float(x) for x in self.iou_before],
                "iou_after": [_json_float(x) for x in self.iou_after]}

    @classmethod
    def from_sidecar(cls, side: dict[str, Any], source: str, num_classes: int) -> ClassCalibration | None:
        """The sidecar's ``"calibration"`` (None if absent); :class:`ModelError` naming the file and field
        when it is malformed or was fitted on another ONNX file."""
        d = side.get("calibration")
        if d is None:
            return None
        if not isinstance(d, dict):
            raise ModelError(f"{source}: field 'calibration' must be an object")
        w = d.get("class_weights")
        if (not isinstance(w, list) or len(w) != num_classes
                or not all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in w)):
            raise ModelError(f"{source}: field 'calibration.class_weights' must be {num_classes} positive numbers, "
                             f"got {w!r}")
        sha = d.get("onnx_sha256", "")
        if sha and side.get("onnx_sha256") and sha != side["onnx_sha256"]:
            raise ModelError(f"{source}: field 'calibration.onnx_sha256' is another model file's (fitted before a "
                             "re-export?): run 'linemark calibrate' again")
        return cls(tuple(float(x) for x in w), str(sha), dict(d.get("fitted_on") or {}),
                   tuple(float("nan") if x is None else float(x) for x in d.get("iou_before") or ()),
                   tuple(float("nan") if x is None else float(x) for x in d.get("iou_after") or ()))


def _json_float(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 4)


def line_iou(confusion: np.ndarray) -> np.ndarray:
    """(C, C) confusion (rows labelled, columns predicted) -> (C - 1,) IoU of the line classes (NaN where a
    class is neither labelled nor predicted)."""
    return confusion_iou(confusion)[1:]


class CalibrationSet:
    """The frames to fit on, reduced as they arrive: the confusion of the pixels no candidate weighting can
    flip, and the probabilities and labels of those it can. ``max_ratio``: the largest ratio of two class
    weights the search can reach (grid max / grid min, and against the background's fixed 1)."""

    def __init__(self, num_classes: int = 4, grid: tuple[float, ...] = WEIGHT_GRID) -> None:
        self.num_classes = num_classes
        self.grid = tuple(sorted(grid))
        lo, hi = min(self.grid + (1.0,)), max(self.grid + (1.0,))
        self.max_ratio = hi / lo
        self.fixed = np.zeros((num_classes, num_classes), np.int64)
        self._p: list[np.ndarray] = []
        self._g: list[np.ndarray] = []
        self.frames = 0

    def add(self, probs: np.ndarray, labels: np.ndarray) -> None:
        """(C, H, W) softmax probabilities and (H, W) class ids (255: not scored) of one frame."""
        p = np.asarray(probs, np.float32)
        g = np.asarray(labels)
        C = self.num_classes
        if p.ndim != 3 or p.shape[0] != C or p.shape[1:] != g.shape:
            raise ValueError(f"CalibrationSet.add: probabilities {p.shape} and labels {g.shape} do not match "
                             f"{C} classes")
        keep = g != 255
        p = p[:, keep].T                                   # (N, C)
        g = g[keep].astype(np.int64)
        if g.size and g.max() >= C:
            raise ValueError(f"CalibrationSet.add: label {int(g.max())} outside 0..{C - 1} (255: not scored)")
        top2 = np.partition(p, C - 2, axis=1)[:, C - 2:]   # second largest, largest
        free = top2[:, 0] * self.max_ratio >= top2[:, 1]
        q = p[~free].argmax(1)
        self.fixed += np.bincount(g[~free] * C + q, minlength=C * C).reshape(C, C)
        self._p.append(p[free].astype(np.float16))
        self._g.append(g[free])
        self.frames += 1

    @classmethod
    def merged(cls, sets: Iterable[CalibrationSet]) -> CalibrationSet:
        """One set holding the frames of ``sets`` (same classes and grid), without adding them again."""
        sets = list(sets)
        if not sets:
            raise ValueError("CalibrationSet.merged: no sets")
        out = cls(sets[0].num_classes, sets[0].grid)
        for cs in sets:
            if cs.num_classes != out.num_classes or cs.grid != out.grid:
                raise ValueError("CalibrationSet.merged: the sets differ in classes or grid")
            out.fixed += cs.fixed
            out._p += cs._p
            out._g += cs._g
            out.frames += cs.frames
        return out

    @property
    def free_pixels(self) -> int:
        return int(sum(len(g) for g in self._g))

    def confusion(self, weights: tuple[float, ...]) -> np.ndarray:
        """(C, C) confusion of every added pixel with ``labels = argmax(w * p)``."""
        C = self.num_classes
        w = np.asarray(weights, np.float32)
        out = self.fixed.copy()
        if self._g:
            p = np.concatenate(self._p).astype(np.float32)
            g = np.concatenate(self._g)
            q = (p * w).argmax(1)
            out += np.bincount(g * C + q, minlength=C * C).reshape(C, C)
        return out

    def fit(self, rounds: int = ROUNDS) -> tuple[tuple[float, ...], np.ndarray, np.ndarray]:
        """Coordinate descent from all-ones: per line class in turn, the grid value that maximises the mean
        line IoU with the others held. Returns the weights and the line IoU before and after."""
        if not self.frames:
            raise ValueError("CalibrationSet.fit: no frames added")
        C = self.num_classes
        if self._g:  # concatenate once for the search
            self._p, self._g = [np.concatenate(self._p)], [np.concatenate(self._g)]
        w = [1.0] * C
        before = line_iou(self.confusion(tuple(w)))
        best = float(np.nanmean(before)) if np.isfinite(before).any() else -1.0
        for _ in range(rounds):
            moved = False
            for c in range(1, C):
                for v in self.grid:
                    if v == w[c]:
                        continue
                    cand = list(w)
                    cand[c] = v
                    iou = line_iou(self.confusion(tuple(cand)))
                    s = float(np.nanmean(iou)) if np.isfinite(iou).any() else -1.0
                    if s > best + 1e-9:
                        best, w, moved = s, cand, True
            if not moved:
                break
        return tuple(w), before, line_iou(self.confusion(tuple(w)))


def fit_class_weights(frames: Iterable[tuple[np.ndarray, np.ndarray]], num_classes: int = 4,
                      grid: tuple[float, ...] = WEIGHT_GRID, rounds: int = ROUNDS):
    """``(probs (C, H, W), labels (H, W))`` pairs -> (weights, line IoU before, after); see :class:`CalibrationSet`."""
    cs = CalibrationSet(num_classes, grid)
    for p, g in frames:
        cs.add(p, g)
    return cs.fit(rounds)

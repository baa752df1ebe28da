"""Evaluation metrics of the network (numpy, torch-free): per-class IoU and box AP/AR at an IoU threshold.

* IoU per class, accumulated over a set: ``sum |P & G| / sum |P | G|`` (classes absent from both count
  as NaN, not 1), with the precision, recall and confusion matrix it comes from (:class:`SegMeter`). Ground-truth pixels labelled 255 (paint hidden behind a car in the stitched BEV,
  :data:`linemark.net.cache.IGNORE`) are left out of both.
* AP (VOC all-point interpolation over the precision/recall curve) and AR (recall at the threshold and at
  all scores kept) of vehicle boxes per view at IoU >= 0.7, the paper's Table 6 criterion. As in KITTI,
  ground-truth boxes that are mostly hidden (occlusion > 0.5) or tiny (box height < 1/16 of the image
  height, 12 px at 192, i.e. cars far down the aisle) are "ignore" regions (:func:`eval_ignore`): a
  detection matching one is neither a TP nor an FP, and they are not counted as misses.
* Ground-contact key point error (:class:`ContactMeter`): per view, detections (by score) are paired
  greedily with the unpaired ground-truth box of highest IoU >= 0.5 (both with a key point); the error is
  the predicted minus the true key point, in the pixels the boxes are given in. Reported: the median and
  90th percentile of its length and the median of each component (a bias, e.g. a head that shrinks its
  offsets towards the box centre). The key point places the stationary-vehicle boundary line on the
  ground, so this is the network's share of that line's lateral error.
* Box tightness (:class:`BoxFitMeter`): the same pairing at IoU >= 0.5 against the counted cars; per pair
  its IoU and edge errors, so a low AP at 0.7 reads as loose boxes or as missed cars.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def pairwise_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4) x (M, 4) XYXY -> (N, M) IoU."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), 1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), 1)
    return inter / np.maximum(area_a[:, None] + area_b[None] - inter, 1e-9)


EVAL_MAX_OCCLUSION = 0.5
EVAL_MIN_HEIGHT_FRAC = 1 / 16


def eval_ignore(boxes_xyxy: np.ndarray, occlusion: np.ndarray, image_height: int) -> np.ndarray:
    """(N,) bool: ground-truth boxes excluded from AP/AR (see module docstring)."""
    b = np.asarray(boxes_xyxy, np.float64).reshape(-1, 4)
    return (np.asarray(occlusion).reshape(-1) > EVAL_MAX_OCCLUSION) | (b[:, 3] - b[:, 1] < EVAL_MIN_HEIGHT_FRAC * image_height)


def confusion_iou(confusion: np.ndarray) -> np.ndarray:
    """(..., C, C) confusion (rows labelled, columns predicted) -> (..., C) IoU per class; NaN for a class
    absent from both."""
    tp = np.diagonal(confusion, axis1=-2, axis2=-1).astype(np.float64)
    union = confusion.sum(-2) + confusion.sum(-1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / np.maximum(union, 1), np.nan)


def bootstrap_iou_std(confusions: np.ndarray, resamples: int = 2000, seed: int = 0) -> np.ndarray:
    """(S, C, C) one confusion matrix per sequence -> (C,) standard deviation of the pooled IoU per class when
    the S sequences are resampled with replacement (``resamples`` times, seeded: the same numbers every run).
    The test sets are a few layouts (sequences), and the pixels of one layout are not independent, so the
    sequence is the unit; NaN for a class that no resample scores, 0 for a single sequence."""
    confusions = np.asarray(confusions, np.int64)
    s = len(confusions)
    if s == 0:
        return np.full(confusions.shape[1] if confusions.ndim == 3 else 0, np.nan)
    rng = np.random.default_rng(seed)
    iou = confusion_iou(confusions[rng.integers(0, s, (resamples, s))].sum(axis=1))   # (R, C)
    with np.errstate(invalid="ignore"):
        return np.array([np.nanstd(col) if np.isfinite(col).any() else np.nan for col in iou.T])


@dataclass
class SegMeter:
    """Accumulates the confusion matrix of the classes over frames: ``confusion[g, p]`` counts the
    pixels labelled ``g`` and predicted ``p``. IoU, precision, recall and the confusions all follow from it."""

    num_classes: int = 4
    confusion: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.confusion = np.zeros((self.num_classes, self.num_classes), np.int64)

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        """(H, W) predicted and ground-truth class ids; ground truth 255 (hidden paint) is not scored."""
        c = self.num_classes
        keep = gt != 255
        g = np.asarray(gt)[keep].astype(np.int64)
        q = np.asarray(pred)[keep].astype(np.int64)
        if g.size and (g.max() >= c or q.max() >= c or min(g.min(), q.min()) < 0):
            raise ValueError(f"SegMeter.add: class ids must lie in 0..{c - 1} (or 255 in the ground truth), "
                             f"got labels {g.min()}..{g.max()}, predictions {q.min()}..{q.max()}")
        self.confusion += np.bincount(g * c + q, minlength=c * c).reshape(c, c)

    def iou(self) -> np.ndarray:
        """(C,) ``|P & G| / |P | G|`` per class; NaN for a class absent from both."""
        return confusion_iou(self.confusion)

    def precision(self) -> np.ndarray:
        """(C,) the predicted pixels of each class that carry its label; NaN where none is predicted."""
        tp, pred = np.diag(self.confusion), self.confusion.sum(0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(pred > 0, tp / np.maximum(pred, 1), np.nan)

    def recall(self) -> np.ndarray:
        """(C,) the labelled pixels of each class predicted as it; NaN where none is labelled."""
        tp, lab = np.diag(self.confusion), self.confusion.sum(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(lab > 0, tp / np.maximum(lab, 1), np.nan)

    def confusion_fractions(self) -> np.ndarray:
        """(C, C) each label's pixels by predicted class (rows sum to 1; NaN rows for absent labels)."""
        n = self.confusion.sum(1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, self.confusion / np.maximum(n, 1), np.nan)


@dataclass
class DetMeter:
    """Accumulates matched detections per frame for AP/AR at ``iou_threshold``."""

    iou_threshold: float = 0.7
    scores: list = field(default_factory=list)
    tp: list = field(default_factory=list)
    num_gt: int = 0

    def add(self, det_boxes: np.ndarray, det_scores: np.ndarray, det_cam: np.ndarray,
            gt_boxes: np.ndarray, gt_cam: np.ndarray, gt_ignore: np.ndarray | None = None) -> None:
        """One frame: detections and ground truth of all views (camera indices select the view);
        ``gt_ignore`` (N,) bool marks ignore regions."""
        det_cam, gt_cam = np.asarray(det_cam).reshape(-1), np.asarray(gt_cam).reshape(-1)
        ign_all = np.zeros(len(gt_cam), bool) if gt_ignore is None else np.asarray(gt_ignore, bool).reshape(-1)
        for v in np.union1d(np.unique(det_cam), np.unique(gt_cam)):
            d = np.nonzero(det_cam == v)[0]
            g = np.nonzero(gt_cam == v)[0]
            ignore = ign_all[g]
            self.num_gt += int((~ignore).sum())
            d = d[np.argsort(-np.asarray(det_scores)[d], kind="stable")]
            ious = pairwise_iou(np.asarray(det_boxes)[d], np.asarray(gt_boxes)[g])
            taken = np.zeros(len(g), bool)
            for r, di in enumerate(d):
                s = float(det_scores[di])
                if len(g) == 0:
                    self.scores.append(s), self.tp.append(False)
                    continue
                cand = np.where(taken | ignore, -1.0, ious[r])
                j = int(np.argmax(cand))
                if cand[j] >= self.iou_threshold:
                    taken[j] = True
                    self.scores.append(s), self.tp.append(True)
                elif ignore.any() and (ious[r][ignore] >= 0.5).any():
                    continue  # on an ignored (hidden/tiny) car: neither TP nor FP
                else:
                    self.scores.append(s), self.tp.append(False)

    def ap_ar(self) -> tuple[float, float]:
        """(AP, AR): VOC all-point AP and the recall of all kept detections."""
        if self.num_gt == 0:
            return float("nan"), float("nan")
        if not self.scores:
            return 0.0, 0.0
        order = np.argsort(-np.asarray(self.scores), kind="stable")
        tp = np.asarray(self.tp, bool)[order]
        ctp, cfp = np.cumsum(tp), np.cumsum(~tp)
        recall = ctp / self.num_gt
        precision = ctp / np.maximum(ctp + cfp, 1)
        mrec = np.concatenate([[0.0], recall, [1.0]])
        mpre = np.concatenate([[0.0], precision, [0.0]])
        mpre = np.maximum.accumulate(mpre[::-1])[::-1]
        idx = np.nonzero(mrec[1:] != mrec[:-1])[0]
        ap = float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))
        return ap, float(recall[-1])


def greedy_pairs(det_boxes: np.ndarray, det_scores: np.ndarray, det_cam: np.ndarray, gt_boxes: np.ndarray,
                 gt_cam: np.ndarray, min_iou: float, det_ok: np.ndarray | None = None,
                 gt_ok: np.ndarray | None = None) -> list[tuple[int, int, float]]:
    """Per view, detections by decreasing score each take the unpaired ground-truth box of highest IoU
    if it is >= ``min_iou``; ``det_ok``/``gt_ok`` (bool) leave boxes out. -> [(det index, gt index, IoU)]."""
    det_cam, gt_cam = np.asarray(det_cam).reshape(-1), np.asarray(gt_cam).reshape(-1)
    det_ok = np.ones(len(det_cam), bool) if det_ok is None else np.asarray(det_ok, bool).reshape(-1)
    gt_ok = np.ones(len(gt_cam), bool) if gt_ok is None else np.asarray(gt_ok, bool).reshape(-1)
    pairs = []
    for v in np.intersect1d(det_cam, gt_cam):
        d = np.flatnonzero((det_cam == v) & det_ok)
        g = np.flatnonzero((gt_cam == v) & gt_ok)
        if len(d) == 0 or len(g) == 0:
            continue
        d = d[np.argsort(-np.asarray(det_scores)[d], kind="stable")]
        ious = pairwise_iou(np.asarray(det_boxes)[d], np.asarray(gt_boxes)[g])
        taken = np.zeros(len(g), bool)
        for r, di in enumerate(d):
            cand = np.where(taken, -1.0, ious[r])
            j = int(np.argmax(cand))
            if cand[j] >= min_iou:
                taken[j] = True
                pairs.append((int(di), int(g[j]), float(cand[j])))
    return pairs


@dataclass
class BoxFitMeter:
    """How tight the found boxes are: detections paired with ground-truth boxes at IoU >= ``min_iou``
    (:func:`greedy_pairs`, ignore regions left out), and per pair its IoU, its edge errors (predicted -
    true x1, y1, x2, y2) and its size ratios. Separates "found but boxed loosely" from "missed" when the
    AP is scored at 0.7."""

    min_iou: float = 0.5
    ious: list = field(default_factory=list)
    edges: list = field(default_factory=list)       # (4,) per pair, the boxes' pixels
    log_size: list = field(default_factory=list)    # (log w_pred / w_true, log h_pred / h_true) per pair

    def add(self, det_boxes: np.ndarray, det_scores: np.ndarray, det_cam: np.ndarray, gt_boxes: np.ndarray,
            gt_cam: np.ndarray, gt_ignore: np.ndarray | None = None) -> None:
        """One frame of all views, as :meth:`DetMeter.add`."""
        db, gb = np.asarray(det_boxes, np.float64).reshape(-1, 4), np.asarray(gt_boxes, np.float64).reshape(-1, 4)
        ok = None if gt_ignore is None else ~np.asarray(gt_ignore, bool).reshape(-1)
        for di, gj, iou in greedy_pairs(db, det_scores, det_cam, gb, gt_cam, self.min_iou, gt_ok=ok):
            self.ious.append(iou)
            self.edges.append(db[di] - gb[gj])
            wh_d, wh_g = db[di, 2:] - db[di, :2], gb[gj, 2:] - gb[gj, :2]
            self.log_size.append(np.log(np.maximum(wh_d, 1e-6) / np.maximum(wh_g, 1e-6)))

    def summary(self, at: float = 0.7) -> dict[str, float]:
        """``n`` pairs, ``iou_median``, ``frac_at`` (pairs with IoU >= ``at``), ``edge_mae_median``
        (median |edge error| over the four edges), ``edge_<x1|y1|x2|y2>_abs_median``, ``w_bias``/``h_bias``
        (median size ratio - 1); NaN without pairs."""
        keys = ("iou_median", "frac_at", "edge_mae_median", "edge_x1_abs_median", "edge_y1_abs_median",
                "edge_x2_abs_median", "edge_y2_abs_median", "w_bias", "h_bias")
        if not self.ious:
            return {"n": 0, **{k: float("nan") for k in keys}}
        e, ls, iou = np.abs(np.asarray(self.edges)), np.asarray(self.log_size), np.asarray(self.ious)
        med = np.median(e, 0)
        return {"n": len(iou), "iou_median": float(np.median(iou)), "frac_at": float((iou >= at).mean()),
                "edge_mae_median": float(np.median(e)),
                **{f"edge_{k}_abs_median": float(m) for k, m in zip(("x1", "y1", "x2", "y2"), med, strict=True)},
                "w_bias": float(np.expm1(np.median(ls[:, 0]))), "h_bias": float(np.expm1(np.median(ls[:, 1])))}


@dataclass
class ContactMeter:
    """Accumulates ground-contact key point errors of detections paired with ground-truth boxes."""

    min_iou: float = 0.5
    errors: list = field(default_factory=list)      # (du, dv) per pair
    cameras: list = field(default_factory=list)

    def add(self, det_boxes: np.ndarray, det_scores: np.ndarray, det_cam: np.ndarray, det_kp: np.ndarray,
            gt_boxes: np.ndarray, gt_cam: np.ndarray, gt_kp: np.ndarray) -> None:
        """One frame of all views: boxes (N, 4) / (M, 4), scores (N,), cameras, key points (N, 2) / (M, 2)
        (NaN: none)."""
        det_cam, gt_cam = np.asarray(det_cam).reshape(-1), np.asarray(gt_cam).reshape(-1)
        det_kp = np.asarray(det_kp, np.float64).reshape(-1, 2)
        gt_kp = np.asarray(gt_kp, np.float64).reshape(-1, 2)
        for di, gj, _ in greedy_pairs(det_boxes, det_scores, det_cam, gt_boxes, gt_cam, self.min_iou,
                                      np.all(np.isfinite(det_kp), axis=1), np.all(np.isfinite(gt_kp), axis=1)):
            self.errors.append(det_kp[di] - gt_kp[gj])
            self.cameras.append(int(det_cam[di]))

    def summary(self, scale: float = 1.0) -> dict[str, float]:
        """``n``, ``err_median``, ``err_p90`` (length), ``du_median``, ``dv_median`` (signed), x ``scale``
        (e.g. network input px -> image px); NaN without pairs."""
        if not self.errors:
            return {"n": 0, "err_median": float("nan"), "err_p90": float("nan"), "du_median": float("nan"),
                    "dv_median": float("nan")}
        e = np.asarray(self.errors) * scale
        n = np.hypot(e[:, 0], e[:, 1])
        return {"n": len(e), "err_median": float(np.median(n)), "err_p90": float(np.percentile(n, 90)),
                "du_median": float(np.median(e[:, 0])), "dv_median": float(np.median(e[:, 1]))}

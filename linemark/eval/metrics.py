"""Accumulated metrics over frames (paper §4.2, §4.4): FD/MD per landmark type, slope/intercept errors,
vehicle AP/AR at IoU 0.7, segmentation IoU. See ``docs/metrics.md``.

* ``fd_pct`` = 100 * false detections / detections (a detection is false when it matches no
  ground-truth line of its type, :mod:`linemark.eval.matching`);
* ``md_pct`` = 100 * missed eligible ground-truth lines / eligible ground-truth lines;
* ``dC0`` = |slope - slope_gt| (px/px), ``dC1`` = |intercept - intercept_gt| (BEV px) of each matched
  pair, in the parametrisation of :mod:`linemark.backend.kalman` chosen by the ground-truth heading
  (for lines along the heading: ``u = slope (v - ego_v) + intercept``, the paper's C0 and C1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from linemark.backend.kalman import choose_axis, measurement
from linemark.eval.matching import FrameMatch, GtSegment, MatchRule
from linemark.geometry.bev import BevSpec
from linemark.landmarks import NUM_MASK_CLASSES, LandmarkType, MaskClass
from linemark.net.metrics import DetMeter, eval_ignore, pairwise_iou
from linemark.structures import LineDetections, VehicleBoxes


@dataclass
class TypeCounts:
    detections: int = 0
    false_detections: int = 0
    gt_lines: int = 0
    missed: int = 0

    @property
    def fd_pct(self) -> float | None:
        return 100.0 * self.false_detections / self.detections if self.detections else None

    @property
    def md_pct(self) -> float | None:
        return 100.0 * self.missed / self.gt_lines if self.gt_lines else None

    def to_json(self) -> dict:
        def r(x):
            return None if x is None else round(x, 4)
        return {"fd_pct": r(self.fd_pct), "md_pct": r(self.md_pct), "detections": self.detections,
                "false_detections": self.false_detections, "gt_lines": self.gt_lines, "missed": self.missed}


def _gt_params(gt: GtSegment, spec: BevSpec) -> tuple[str, np.ndarray]:
    d = gt.direction
    heading = float(np.arctan2(d[1], d[0]))
    heading = (heading + np.pi / 2) % np.pi - np.pi / 2
    axis = choose_axis(heading)
    return axis, measurement((gt.p0 + gt.p1) / 2, heading, axis, spec)


def pair_param_errors(dets: LineDetections, match: FrameMatch, spec: BevSpec,
                      rule: MatchRule | None = None, signed: bool = False) -> list[tuple[int, int, float, float]]:
    """(type, gt instance id, dC0, dC1) of every detection matched to an eligible ground-truth line
    (``signed``: detection - ground truth instead of the absolute difference)."""
    eligible = match.eligible(rule or MatchRule())
    out = []
    for i in np.nonzero(match.det_gt >= 0)[0]:
        j = int(match.det_gt[i])
        if not eligible[j]:
            continue
        gt = match.gts[j]
        axis, z_gt = _gt_params(gt, spec)
        z = measurement(dets.center_m[i], float(dets.heading_rad[i]), axis, spec)
        d0, d1 = float(z[3] - z_gt[3]), float(z[2] - z_gt[2])
        out.append((int(gt.type), gt.instance_id, d0, d1) if signed else (int(gt.type), gt.instance_id, abs(d0), abs(d1)))
    return out


@dataclass
class LineScorer:
    """Accumulates FD/MD counts and per-pair slope/intercept errors over frames."""

    spec: BevSpec
    rule: MatchRule = field(default_factory=MatchRule)
    counts: dict[LandmarkType, TypeCounts] = field(default_factory=lambda: {t: TypeCounts() for t in LandmarkType})
    errors: list[tuple[int, int, int, float, float]] = field(default_factory=list)   # frame, type, gt id, dC0, dC1
    signed: list[tuple[float, float]] = field(default_factory=list)   # the same rows' dC0, dC1 with their sign
    # one row per scored frame: (frame, then per type in LandmarkType order: detections, false, gt lines, missed)
    frame_counts: list[tuple[int, ...]] = field(default_factory=list)

    def add(self, frame_index: int, dets: LineDetections, match: FrameMatch) -> None:
        eligible = match.eligible(self.rule)
        row = [int(frame_index)]
        for t in LandmarkType:
            c = self.counts[t]
            is_t = dets.type == int(t)
            g_t = np.array([int(g.type) == int(t) for g in match.gts], bool)
            n = (int(is_t.sum()), int((is_t & (match.det_gt < 0)).sum()), int((g_t & eligible).sum()),
                 int((g_t & eligible & (match.gt_det < 0)).sum()))
            c.detections += n[0]
            c.false_detections += n[1]
            c.gt_lines += n[2]
            c.missed += n[3]
            row += n
        self.frame_counts.append(tuple(row))
        for t, gid, d0, d1 in pair_param_errors(dets, match, self.spec, self.rule, signed=True):
            self.errors.append((frame_index, t, gid, abs(d0), abs(d1)))
            self.signed.append((d0, d1))

    def error_array(self) -> np.ndarray:
        """(E, 5) rows (frame, type, gt instance id, dC0, dC1)."""
        return np.array(self.errors, np.float64).reshape(-1, 5)


def camera_heights(rig, camera: np.ndarray) -> np.ndarray:
    """(N,) image height in pixels of each box's camera (``camera``: indices into CAMERA_ORDER)."""
    from linemark.geometry.rig import CAMERA_ORDER

    h = np.array([rig[c].image_size[1] for c in CAMERA_ORDER], np.float64)
    return h[np.asarray(camera, np.int64).reshape(-1)]


box_iou = pairwise_iou  # (N, 4), (M, 4) XYXY -> (N, M) IoU: the network metric's one definition


@dataclass
class BoxScorer(DetMeter):
    """Vehicle detection AP / AR at IoU 0.7 for the pipeline evaluation: the network's protocol
    (:class:`linemark.net.metrics.DetMeter`: per camera image, greedy by score, VOC all-point AP; mostly
    hidden or tiny ground-truth boxes are ignore regions, :func:`~linemark.net.metrics.eval_ignore`), fed
    with :class:`VehicleBoxes`, so that ``linemark eval`` and the network's test report score boxes alike."""

    def add_boxes(self, det: VehicleBoxes, gt: VehicleBoxes, occlusion: np.ndarray | None = None,
                  image_height: np.ndarray | float | None = None) -> None:
        """One frame. ``occlusion`` (N,) of the ground-truth boxes and ``image_height`` (scalar or (N,) per
        box's camera) give the ignore regions; without them every ground-truth box counts."""
        ignore = None
        if occlusion is not None and image_height is not None and len(gt):
            ignore = eval_ignore(gt.boxes_xyxy, occlusion, image_height)
        self.add(det.boxes_xyxy, det.scores, det.camera, gt.boxes_xyxy, gt.camera, ignore)

    def merge(self, other: DetMeter) -> None:
        """Add another scorer's matches (shards, sequences)."""
        self.scores += other.scores
        self.tp += other.tp
        self.num_gt += other.num_gt

    def ap_ar(self) -> tuple[float | None, float | None]:
        """(AP, AR); None without ground-truth boxes (JSON null)."""
        if self.num_gt == 0:
            return None, None
        return DetMeter.ap_ar(self)


@dataclass
class SegScorer:
    """Confusion matrix over BEV pixels -> per-class IoU and mean IoU of the painted classes."""

    confusion: np.ndarray = field(default_factory=lambda: np.zeros((NUM_MASK_CLASSES, NUM_MASK_CLASSES), np.int64))

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        k = NUM_MASK_CLASSES
        idx = gt.astype(np.int64).reshape(-1) * k + np.clip(pred.astype(np.int64).reshape(-1), 0, k - 1)
        self.confusion += np.bincount(idx, minlength=k * k).reshape(k, k)

    def iou(self) -> dict[str, float | None]:
        c = self.confusion
        out: dict[str, float | None] = {}
        for m in MaskClass:
            union = c[m, :].sum() + c[:, m].sum() - c[m, m]
            out[m.name.lower()] = float(c[m, m] / union) if union else None
        painted = [out[m.name.lower()] for m in MaskClass if m != MaskClass.BACKGROUND and out[m.name.lower()] is not None]
        out["mean_painted"] = float(np.mean(painted)) if painted else None
        return out

"""Evaluation (paper §4.2, §4.4.4): line matching, FD/MD, dC0/dC1 curves, vehicle AP/AR, segmentation IoU."""

from linemark.eval import metrics
from linemark.eval.matching import MatchRule, gt_segments, match_frame
from linemark.eval.report import (
           NoGroundTruthError,
           SequenceEval,
           evaluate_sequence,
           format_report,
           merge,
           report_json,
)

__all__ = ["MatchRule", "NoGroundTruthError", "SequenceEval", "evaluate_sequence", "format_report", "gt_segments",
           "match_frame", "merge", "metrics", "report_json"]

"""Which frames are turning (linemark/eval/motion.py) and the report's split of the p95 by motion."""

import math

import numpy as np
import pytest

from linemark.eval.metrics import LineScorer
from linemark.eval.motion import turning_frames, yaw_of
from linemark.eval.report import SequenceEval, _common_pairs
from linemark.geometry.bev import BevSpec


def pose(yaw_deg: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def test_yaw_of_reads_the_pose_and_nan_for_missing_or_broken():
    assert yaw_of(pose(30.0)) == pytest.approx(math.radians(30.0))
    assert math.isnan(yaw_of(None))
    bad = pose(10.0)
    bad[0, 3] = np.nan
    assert math.isnan(yaw_of(bad))
    assert math.isnan(yaw_of(np.eye(3)))


def test_a_turn_and_the_window_after_it():
    t = np.arange(40) * 0.1                       # 10 frames/s
    yaw = np.zeros(40)
    yaw[10:20] = np.radians(np.arange(1, 11) * 2.0)   # 2 deg per frame = 20 deg/s in frames 10-19
    yaw[20:] = yaw[19]
    out = turning_frames(t, yaw)                  # 5 deg/s, 1.5 s
    assert not out[:10].any()
    assert out[10:20].all()
    # frame 19 is the last fast one: turning for 1.5 s (15 frames) after it, then straight again
    assert out[20:35].all() and not out[35:].any()
    assert not turning_frames(t, yaw, window_s=0.0)[20:].any()
    assert not turning_frames(t, yaw, rate_deg_s=25.0).any()


def test_the_rate_is_per_second_and_unwrapped():
    # 0.4 deg per frame is 4 deg/s at 10 frames/s (straight) but 8 deg/s at 20 frames/s (turning)
    yaw = np.radians(np.arange(30) * 0.4)
    assert not turning_frames(np.arange(30) * 0.1, yaw).any()
    assert turning_frames(np.arange(30) * 0.05, yaw)[1:].all()
    # through +-180 deg: +179.8 -> -180 is a 0.2 deg step, not 359.8
    across = np.radians([178.8, 179.0, 179.2, 179.4, 179.6, 179.8, -180.0, -179.8])
    assert not turning_frames(np.arange(8) * 0.1, across).any()


def test_missing_poses_have_no_rate_and_the_next_compares_over_the_gap():
    t = np.arange(10) * 0.1
    yaw = np.radians([0, 0, 0, np.nan, np.nan, np.nan, 0.9, 0.9, 0.9, 0.9])
    # 0.9 deg over 0.4 s (2.25 deg/s): straight, though the step from the last pose is one frame in the index
    assert not turning_frames(t, yaw).any()
    yaw[6:] = np.radians(3.0)                     # 3 deg over 0.4 s = 7.5 deg/s: turning from frame 6
    out = turning_frames(t, yaw)
    assert not out[:6].any() and out[6:].all()
    assert not turning_frames(t, np.full(10, np.nan)).any()
    assert not turning_frames([0.0], [0.0]).any()


@pytest.mark.parametrize("args, msg", [
    (([0.0, 0.1], [0.0]), "2 timestamps but 1"),
    (([0.0, 0.0], [0.0, 0.0]), "strictly increasing"),
    (([0.0, np.nan], [0.0, 0.0]), "strictly increasing"),
])
def test_bad_input_is_refused(args, msg):
    with pytest.raises(ValueError, match=msg):
        turning_frames(*args)
    with pytest.raises(ValueError, match="must be >= 0"):
        turning_frames([0.0, 0.1], [0.0, 0.0], rate_deg_s=-1.0)


def test_set_motion_without_increasing_time_gives_no_split():
    ev = SequenceEval(["s"], "gt", True)
    ev.set_motion([(0, 0.0, 0.0), (1, 0.1, 0.5)])
    assert ev.turning == {0: False, 1: True}
    ev.set_motion([(0, 0.0, 0.0), (1, 0.0, 0.5)])
    assert ev.turning == {}


def test_common_pairs_split_by_motion_adds_up():
    spec = BevSpec()
    raw, filt = LineScorer(spec), LineScorer(spec)
    # frames 0-3 straight, 4-5 turning; one painted (parking, 1) and one boundary (4) line per frame
    for fr in range(6):
        for t, gid in ((1, 7), (4, 9)):
            raw.errors.append((fr, t, gid, 0.01 * (fr + 1), 1.0 * (fr + 1)))
            filt.errors.append((fr, t, gid, 0.005 * (fr + 1), 0.5 * (fr + 1)))
    turning = {fr: fr >= 4 for fr in range(6)}
    c = _common_pairs(raw, filt, turning)
    bm = c["by_motion"]
    assert bm["turning_frames"] == 2 and bm["frames"] == 6
    assert bm["straight"]["all"]["raw"]["dC0"]["n"] == 8 and bm["turning"]["all"]["raw"]["dC0"]["n"] == 4
    assert bm["straight"]["painted"]["raw"]["dC0"]["n"] == 4 and bm["turning"]["painted"]["raw"]["dC0"]["n"] == 2
    assert bm["straight"]["all"]["p95_reduction_pct"]["dC0"] == pytest.approx(50.0)
    assert "by_motion" not in _common_pairs(raw, filt)

"""Key-point precision per camera (linemark/eval/keypoints.py)."""

import dataclasses
import json

import numpy as np
import pytest

from linemark.eval.keypoints import (
    KeypointErrors,
    bias_share,
    format_summary,
    main,
    pair_keypoints,
    spread_table,
    summarize,
)
from linemark.geometry.ipm import ground_to_pixel
from linemark.geometry.rig import CAMERA_ORDER, CameraName
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.structures import VehicleBoxes

RIG = synthetic_rig((640, 480))


def boxes(cam: str, contacts_m, score=1.0, shift_px=0.0):
    """One box per ground contact point (ego m), drawn around its image in ``cam``."""
    uv = ground_to_pixel(RIG[cam], np.asarray(contacts_m, float))
    b = np.stack([uv[:, 0] - 40 + shift_px, uv[:, 1] - 60, uv[:, 0] + 40 + shift_px, uv[:, 1] + 5], axis=1)
    n = len(b)
    return VehicleBoxes(b, np.full(n, score), np.full(n, CAMERA_ORDER.index(CameraName(cam))), contact_uv=uv)


def test_paired_keypoints_give_the_ground_error_signed_away_from_the_ego():
    gt = boxes("left", [[1.0, 3.0], [4.0, 3.0]])
    det = boxes("left", [[1.0, 3.2], [4.1, 2.9]])          # 0.2 m outward; 0.1 m inward, 0.1 m ahead
    e = pair_keypoints(det, gt, RIG)
    order = np.argsort(e.gt_m[:, 0])
    assert e.lateral_m[order] == pytest.approx([0.2, -0.1], abs=0.01)
    assert e.longitudinal_m[order] == pytest.approx([0.0, 0.1], abs=0.01)
    assert e.camera.tolist() == [2, 2]
    assert e.car_id.tolist() == [-1, -1]          # (these boxes carry no track ids)
    # on the right side "away from the ego" is -y
    r = pair_keypoints(boxes("right", [[1.0, -3.3]]), boxes("right", [[1.0, -3.0]]), RIG)
    assert r.lateral_m == pytest.approx([0.3], abs=0.01)


def test_low_scores_other_cameras_and_poor_overlap_are_not_paired():
    gt = boxes("left", [[1.0, 3.0]])
    assert len(pair_keypoints(boxes("left", [[1.0, 3.0]], score=0.3), gt, RIG).lateral_m) == 0
    assert len(pair_keypoints(boxes("right", [[1.0, -3.0]]), gt, RIG).lateral_m) == 0
    assert len(pair_keypoints(boxes("left", [[1.0, 3.0]], shift_px=70.0), gt, RIG).lateral_m) == 0


def test_summary_pools_the_camera_pairs_and_suggests_their_rms():
    rng = np.random.default_rng(0)
    n = 200
    cam = np.repeat([0, 1, 2, 3], n // 4).astype(np.int8)
    std = np.array([0.4, 0.4, 0.1, 0.1])[cam]
    gt = np.stack([rng.uniform(-8, 8, n), rng.choice([-4.0, 4.0], n)], axis=1)
    lat = rng.normal(0, std)
    s = summarize(KeypointErrors(cam, gt, lat, np.zeros(n)), max_lateral_m=6.0, min_lateral_m=1.0)
    fr = s["pooled"]["front+rear"]["lateral_rms_m"]
    lr = s["pooled"]["left+right"]["lateral_rms_m"]
    assert s["keypoint_std_m"] == [fr, fr, lr, lr]
    assert 0.3 < fr < 0.5 and 0.07 < s["keypoint_std_m"][2] < 0.13
    # key points beyond the lateral range are not summarised
    far = summarize(KeypointErrors(cam, gt * [1, 2], lat, np.zeros(n)), max_lateral_m=6.0, min_lateral_m=1.0)
    assert far["pooled"]["front+rear"]["n"] == 0 and far["keypoint_std_m"] == [None] * 4


def test_spread_table_is_the_rms_error_per_bin_of_the_spread(tmp_path):
    rng = np.random.default_rng(1)
    n = 1600
    x = rng.uniform(0.05, 0.8, n)                              # spread x m per px
    lat = rng.normal(0, 0.5 * x)                               # the error grows with it: std = x / 2
    gt = np.stack([rng.uniform(-8, 8, n), rng.choice([-4.0, 4.0], n)], axis=1)
    err = KeypointErrors(np.full(n, 2, np.int8), gt, lat, np.zeros(n), spread_x_m=x)
    t = spread_table(err, np.ones(n, bool))
    assert len(t["x_m"]) == len(t["std_m"]) == 8 and sum(t["n"]) == n
    assert np.all(np.diff(t["x_m"]) > 0) and np.all(np.diff(t["std_m"]) >= 0)
    assert np.array(t["std_m"]) == pytest.approx(0.5 * np.array(t["x_m"]), rel=0.2)
    s = summarize(err, max_lateral_m=6.0, min_lateral_m=1.0)
    assert s["spread_std"] == t and "keypoint_spread_std" in format_summary(s)
    # a bin whose rms dips below the one before is held at it (more spread is never less noise)
    dip = lat.copy()
    dip[x > 0.6] *= 0.1
    assert np.all(np.diff(spread_table(dataclasses.replace(err, lateral_m=dip), np.ones(n, bool))["std_m"]) >= 0)
    # the picture gains a row for the spread
    import imageio.v3 as iio

    from linemark.eval.keypoints import plot_errors

    plot_errors(tmp_path / "with.png", err, 6.0, 1.0)
    plot_errors(tmp_path / "without.png", KeypointErrors(err.camera, gt, lat, np.zeros(n)), 6.0, 1.0)
    assert iio.imread(tmp_path / "with.png").shape[0] == 1.5 * iio.imread(tmp_path / "without.png").shape[0]
    # too few key points with a spread, or none: no table
    assert spread_table(err, np.arange(n) < 300) is None
    none = KeypointErrors(err.camera, gt, lat, np.zeros(n))
    assert spread_table(none, np.ones(n, bool)) is None and summarize(none, 6.0, 1.0)["spread_std"] is None


def test_summary_gives_the_share_within_the_line_tolerance_and_the_error_magnitude():
    n = 100
    cam = np.full(n, 2, np.int8)
    gt = np.tile([0.0, 3.0], (n, 1))
    lat = np.where(np.arange(n) < 70, 0.1, -0.4)           # 70 within 0.15 m, 30 beyond it, inward
    d = summarize(KeypointErrors(cam, gt, lat, np.zeros(n)), max_lateral_m=6.0, min_lateral_m=1.0)["cameras"]["left"]
    assert d["within_tol_share"] == 0.7
    assert d["lateral_abs_median_m"] == 0.1 and d["lateral_abs_p90_m"] == 0.4
    # the cars far along the ego are left out with max_along_m (the boundary rule reads the BEV's range)
    gt_far = np.where((np.arange(n) >= 70)[:, None], [20.0, 3.0], gt)
    d = summarize(KeypointErrors(cam, gt_far, lat, np.zeros(n)), 6.0, 1.0, max_along_m=8.0)["cameras"]["left"]
    assert d["n"] == 70 and d["within_tol_share"] == 1.0


def test_bias_share_is_the_part_of_the_error_each_car_and_camera_keeps():
    rng = np.random.default_rng(1)
    cars, frames = 40, 30
    car = np.repeat(np.arange(cars), 2 * frames)                      # each car seen by two cameras, 30 frames each
    cam = np.tile(np.repeat([2, 0], frames), cars).astype(np.int8)
    bias = rng.normal(0, 0.2, (cars, 4))[car, cam]                    # a fixed error per (car, camera) ...
    lat = bias + rng.normal(0, 0.2, len(car))                         # ... and as much noise per frame
    gt = np.stack([np.zeros(len(car)), np.full(len(car), 3.0)], axis=1)
    err = KeypointErrors(cam, gt, lat, np.zeros(len(car)), car)
    share, groups = bias_share(err, np.ones(len(car), bool))
    assert groups == 2 * cars
    assert 0.4 < share < 0.65                   # half the mean square, plus the noise left in 30-frame means (1/30)
    noise = KeypointErrors(cam, gt, lat - bias, np.zeros(len(car)), car)
    assert bias_share(noise, np.ones(len(car), bool))[0] < 0.1
    # cars seen fewer than 10 times, or not followed at all, give no share
    assert bias_share(KeypointErrors(cam, gt, lat, np.zeros(len(car))), np.ones(len(car), bool)) == (None, 0)
    few = np.arange(len(car)) % frames < 5
    assert bias_share(err, few)[0] is None
    s = summarize(err, max_lateral_m=6.0, min_lateral_m=1.0)
    assert s["bias_share"] == pytest.approx(share, abs=1e-4) and s["bias_groups"] == 2 * cars
    assert s["cameras"]["left"]["bias_share"] is not None and s["cameras"]["rear"]["n"] == 0
    assert "suggested BackendConfig.car_bias_share (all cameras): 0." in format_summary(s)


def test_cli_on_ground_truth_finds_no_error(tmp_path, capsys):
    from linemark.data import synth
    from linemark.geometry.bev import BevSpec

    seq = synth.generate_sequence(tmp_path / "tiny", 3, 0, image_size=(320, 240), bev_spec=BevSpec(200, 160, 0.06),
                                  progress=False)
    out, png = tmp_path / "kp.json", tmp_path / "kp.png"
    assert main([str(seq), "--perception", "gt", "--no-progress", "--json", str(out), "--max-lateral", "12",
                 "--plot", str(png), "--every", "2"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    d = json.loads(out.read_text())
    paired = [c for c in d["cameras"].values() if c["n"]]
    assert paired and all(c["lateral_rms_m"] == 0.0 and c["within_tol_share"] == 1.0 for c in paired)
    assert "suggested FittingConfig.keypoint_std_m" in capsys.readouterr().out


def test_cli_reports_a_sequence_without_ground_truth(tmp_path, capsys):
    assert main([str(tmp_path / "missing"), "--perception", "gt", "--no-progress"]) == 2
    assert "error:" in capsys.readouterr().err


def test_every_must_be_positive(tmp_path, capsys):
    assert main([str(tmp_path), "--perception", "gt", "--every", "0", "--no-progress"]) == 2
    assert "--every: must be >= 1" in capsys.readouterr().err


def test_write_sidecar_needs_the_network(tmp_path, capsys):
    assert main([str(tmp_path), "--perception", "gt", "--write-sidecar", "--no-progress"]) == 2
    assert "needs --perception net" in capsys.readouterr().err

"""`linemark eval` and evaluate_sequence (linemark/eval/report.py) on the toy sequence."""

import json

import pytest
from _linemark_toy import write_toy_sequence

from linemark.cli import main
from linemark.data.sequence import Sequence
from linemark.eval import NoGroundTruthError, evaluate_sequence, report_json


@pytest.fixture(scope="module")
def seqs(tmp_path_factory):
    root = tmp_path_factory.mktemp("ev")
    return write_toy_sequence(root / "toy", frames=15), write_toy_sequence(root / "nogt", frames=3, has_gt=False)


def test_gt_perception_scores_perfectly_on_painted_lines(seqs):
    d = report_json(evaluate_sequence(Sequence.open(seqs[0]), perception="gt", progress=False))
    for t in ("parking", "lane", "median"):
        c = d["lines"][t]
        assert c["gt_lines"] > 0 and c["fd_pct"] == 0.0 and c["md_pct"] == 0.0, (t, c)
    assert d["vehicles"]["ap_iou0.7"] == pytest.approx(1.0) and d["vehicles"]["ar_iou0.7"] == pytest.approx(1.0)
    assert d["segmentation_iou"]["lane"] == pytest.approx(1.0)
    assert d["errors_filtered"]["all"]["dC0"]["n"] > 0 and "p95_reduction_pct" in d
    # the common pairs split by the ego's motion: every frame is scored for it, and the split adds up
    bm = d["errors_common"]["by_motion"]
    assert bm["frames"] == d["frames"] and 0 <= bm["turning_frames"] <= bm["frames"]
    assert (bm["straight"]["all"]["raw"]["dC0"]["n"] + bm["turning"]["all"]["raw"]["dC0"]["n"]
            == d["errors_common"]["raw"]["dC0"]["n"])
    # the per-frame counts add up to Table 1's, and the interval of an exact run is its figure
    fc = d["frame_counts"]
    assert len(fc["filtered"]) == len(fc["raw"]) == d["frames"] and len(fc["columns"]) == len(fc["raw"][0])
    k = fc["columns"].index("parking.gt_lines")
    assert sum(r[k] for r in fc["filtered"]) == d["lines"]["parking"]["gt_lines"]
    assert d["lines_interval"]["parking"] == {"fd_pct": [0.0, 0.0], "md_pct": [0.0, 0.0]}
    ri = d["errors_common"]["p95_reduction_interval"]
    assert set(ri) == {"dC0", "dC1"} and ri["dC1"][0] <= ri["dC1"][1]
    assert "p95_reduction_interval" in d["errors_common"]["painted"]


def test_cli_json_plot_and_unscorable(seqs, tmp_path, capsys):
    j, p = tmp_path / "e.json", tmp_path / "f.png"
    rc = main(["eval", str(seqs[0]), str(seqs[1]), "--perception", "gt-noisy", "--json", str(j), "--plot", str(p),
               "--no-progress", "--executor", "serial"])
    assert rc == 0
    d = json.loads(j.read_text())
    assert set(d["lines"]["lane"]) >= {"fd_pct", "md_pct", "detections", "false_detections", "gt_lines", "missed"}
    assert len(d["unscored"]) == 1 and "no ground truth" in d["unscored"][0]
    assert p.read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr()
    assert "Table 1" in out.out and "cannot score" in out.err


def test_no_filter_reports_raw_only(seqs, tmp_path):
    j = tmp_path / "e.json"
    assert main(["eval", str(seqs[0]), "--perception", "gt", "--no-filter", "--json", str(j), "--no-progress", "--executor", "serial"]) == 0
    d = json.loads(j.read_text())
    assert d["filtering"] is False and "lines_filtered" not in d and d["lines"] == d["lines_raw"]


def test_only_unscorable_exits_2(seqs, capsys):
    assert main(["eval", str(seqs[1]), "--perception", "gt", "--no-progress", "--executor", "serial"]) == 2
    assert "no ground truth" in capsys.readouterr().err
    with pytest.raises(NoGroundTruthError):
        evaluate_sequence(Sequence.open(seqs[1]), perception="gt", progress=False)


def test_calibrated_masks_need_the_network(seqs, tmp_path, capsys):
    j = tmp_path / "e.json"
    assert main(["eval", str(seqs[0]), "--perception", "gt", "--calibrated-masks", "--json", str(j), "--no-progress"]) == 2
    assert "--calibrated-masks: field 'perception' is 'gt'" in capsys.readouterr().err and not j.exists()


def test_run_without_gt_works_with_gt_perception_refused(seqs, tmp_path, capsys):
    assert main(["run", str(seqs[1]), "--out", str(tmp_path / "o"), "--perception", "gt", "--no-progress", "--executor", "serial"]) == 2
    assert "needs ground truth" in capsys.readouterr().err


def test_cli_boundary_and_keypoint_flags_reach_the_fitting_config(seqs, tmp_path, capsys):
    import argparse

    from linemark.commands.run import add_common, config_from_args
    p = argparse.ArgumentParser()
    add_common(p)
    cfg = config_from_args(p.parse_args(["--boundary-recentre", "0.8", "--keypoint-std", "0.5,0.5,0.3,0.3",
                                         "--keypoint-cameras", "left, right"])).fitting
    assert (cfg.boundary_recentre_m, cfg.keypoint_std_m, cfg.keypoint_cameras) == (0.8, (0.5, 0.5, 0.3, 0.3), ("left", "right"))
    j = tmp_path / "e.json"
    assert main(["eval", str(seqs[0]), "--perception", "gt", "--keypoint-std", "0.5,0.5,0.3,0.3", "--json", str(j),
                 "--no-progress", "--executor", "serial"]) == 0
    assert json.loads(j.read_text())["lines"]["parking"]["fd_pct"] == 0.0
    # bad values: one line naming the field, exit 2
    assert main(["eval", str(seqs[0]), "--keypoint-std", "0.5,x", "--no-progress", "--executor", "serial"]) == 2
    assert main(["eval", str(seqs[0]), "--keypoint-cameras", "top", "--no-progress", "--executor", "serial"]) == 2
    err = capsys.readouterr().err
    assert "keypoint_std_m" in err and "keypoint_cameras" in err


def test_set_overrides_reach_the_configs_typed_and_bad_ones_name_the_field(seqs, tmp_path, capsys):
    import argparse

    from linemark.commands.run import add_common, config_from_args
    p = argparse.ArgumentParser()
    add_common(p)
    cfg = config_from_args(p.parse_args(["--sigma-threshold", "6", "--set", "backend.meas_ref_length_m=0",
                                         "--set", "backend.confirm_hits=3", "--set", "fitting.stroke_tolerance_px=8",
                                         "--set", "backend.boundary_weighted=false", "--set", "backend.car_bias_share=none"]))
    assert (cfg.backend.meas_ref_length_m, cfg.backend.confirm_hits, cfg.fitting.stroke_tolerance_px) == (0.0, 3, 8.0)
    assert cfg.backend.boundary_weighted is False and cfg.backend.car_bias_share is None
    assert cfg.backend.sigma_threshold == 6.0            # the flags still apply; --set comes after them
    assert isinstance(cfg.backend.confirm_hits, int)
    # the run's summary records the overridden config
    out = tmp_path / "run"
    assert main(["run", str(seqs[0]), "--out", str(out), "--perception", "gt", "--set", "backend.meas_ref_length_m=12.5",
                 "--no-progress", "--executor", "serial"]) == 0
    assert json.loads((out / "summary.json").read_text())["config"]["backend"]["meas_ref_length_m"] == 12.5
    # bad input: a one-line error naming the field, exit 2, nothing written
    bad = [("backend.nope=1", "no field 'nope'"), ("backend.confirm_hits=2.5", "'backend.confirm_hits' needs an int"),
           ("backend.meas_ref_length_m=-1", "meas_ref_length_m"), ("fitting.keypoint_std_m=1", "cannot be set"),
           ("tracker.x=1", "SECTION.FIELD=VALUE"), ("backend.boundary_weighted=maybe", "needs a bool")]
    for item, msg in bad:
        j = tmp_path / "bad.json"
        assert main(["eval", str(seqs[0]), "--perception", "gt", "--set", item, "--json", str(j), "--no-progress",
                     "--executor", "serial"]) == 2
        assert not j.exists()
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], (item, err)

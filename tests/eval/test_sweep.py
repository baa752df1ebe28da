"""`python -m linemark.eval.sweep` (linemark/eval/sweep.py) on the toy sequence."""

from __future__ import annotations

import json

import pytest
from _linemark_toy import write_toy_sequence

from linemark.eval.sweep import combinations, main, parse_vary


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return write_toy_sequence(tmp_path_factory.mktemp("sw") / "toy", frames=12)


def test_combinations_first_field_slowest():
    v = parse_vary(["backend.a=1,2", "fitting.b=x, y"])
    assert v == [("backend.a", ["1", "2"]), ("fitting.b", ["x", "y"])]
    assert combinations(v) == [["backend.a=1", "fitting.b=x"], ["backend.a=1", "fitting.b=y"],
                               ["backend.a=2", "fitting.b=x"], ["backend.a=2", "fitting.b=y"]]
    assert combinations([]) == [[]]


def test_one_pooled_row_per_combination(seq, tmp_path, capsys):
    j = tmp_path / "sweep.json"
    assert main([str(seq), str(seq), "--perception", "gt-noisy", "--vary", "backend.meas_ref_length_m=0,32",
                 "--set", "backend.sigma_threshold=6", "--json", str(j), "--no-progress"]) == 0
    rows = json.loads(j.read_text())["rows"]
    assert [r["settings"] for r in rows] == [["backend.sigma_threshold=6", "backend.meas_ref_length_m=0"],
                                            ["backend.sigma_threshold=6", "backend.meas_ref_length_m=32"]]
    # the two sequences are pooled: each row's counts are twice one sequence's
    single = tmp_path / "one.json"
    assert main([str(seq), "--perception", "gt-noisy", "--vary", "backend.meas_ref_length_m=0", "--set",
                 "backend.sigma_threshold=6", "--json", str(single), "--no-progress"]) == 0
    one = json.loads(single.read_text())["rows"][0]
    assert rows[0]["false_missed"] == {t: [2 * a, 2 * b] for t, (a, b) in one["false_missed"].items()}
    assert rows[0]["missed_raw_filtered"] == [2 * v for v in one["missed_raw_filtered"]]
    # noisy lines: the length model changes the filtered errors
    assert rows[0]["p95_reduction_pct"] != rows[1]["p95_reduction_pct"]
    out = capsys.readouterr().out
    assert "backend.meas_ref_length_m=32" in out and "p95 reduction all" in out


def test_bad_settings_are_refused_before_anything_runs(seq, tmp_path, capsys):
    j = tmp_path / "bad.json"
    for args, msg in ((["--vary", "backend.meas_ref_length_m=8,-1"], "meas_ref_length_m"),
                      (["--vary", "backend.nope=1"], "--vary 'backend.nope=1'"),
                      (["--vary", "backend.meas_ref_length_m="], "V1,V2"),
                      (["--set", "fitting.stroke_tolerance_px=x"], "--set 'fitting.stroke_tolerance_px=x'")):
        assert main([str(seq), "--perception", "gt", "--json", str(j), "--no-progress", *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], (args, err)
        assert not j.exists()


def test_baseline_row_and_paired_differences(seq, tmp_path, capsys):
    j = tmp_path / "base.json"
    assert main([str(seq), "--perception", "gt-noisy", "--baseline", "--vary", "backend.sigma_threshold=0.5,8",
                 "--json", str(j), "--no-progress"]) == 0
    rows = json.loads(j.read_text())["rows"]
    assert [r["settings"] for r in rows] == [[], ["backend.sigma_threshold=0.5"], ["backend.sigma_threshold=8"]]
    assert "vs_baseline" not in rows[0] and len(rows[0]["frame_counts"]) == 12
    # 8 px is the default: no difference; 0.5 px rejects detections: the median lines are missed
    assert all(r["diff"] in (0.0, None) for d in rows[2]["vs_baseline"].values() for r in d.values())
    med = rows[1]["vs_baseline"]["median"]["md_pct"]
    assert med["diff"] > 0 and med["interval"][0] <= med["diff"] <= med["interval"][1]
    assert capsys.readouterr().out.count("vs baseline:") == 2

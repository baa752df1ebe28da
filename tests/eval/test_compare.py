"""`python -m linemark.eval.compare` (linemark/eval/compare.py): two eval JSONs of the same frames, paired."""

from __future__ import annotations

import json

import pytest
from _linemark_toy import write_toy_sequence

from linemark.cli import main as linemark_main
from linemark.eval.compare import main


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("cmp")
    seq, other = write_toy_sequence(root / "toy", frames=12), write_toy_sequence(root / "toy2", frames=12)
    out = {}
    for name, s, extra in (("a", seq, []), ("b", seq, ["--set", "backend.sigma_threshold=0.5"]), ("c", other, [])):
        j = root / f"{name}.json"
        assert linemark_main(["eval", str(s), "--perception", "gt-noisy", "--json", str(j), "--no-progress",
                              "--executor", "serial", *extra]) == 0
        out[name] = j
    return out


def test_a_run_against_itself_differs_by_nothing(runs, tmp_path, capsys):
    j = tmp_path / "cmp.json"
    assert main([str(runs["a"]), str(runs["a"]), "--json", str(j)]) == 0
    res = json.loads(j.read_text())["types"]
    for t, rates in res.items():
        for r in rates.values():
            assert r["diff"] in (0.0, None), (t, r)
    assert "within noise" in capsys.readouterr().out


def test_two_settings_of_the_same_frames_are_compared(runs, tmp_path, capsys):
    j = tmp_path / "cmp.json"
    assert main([str(runs["a"]), str(runs["b"]), "--block", "4", "--json", str(j)]) == 0
    d = json.loads(j.read_text())
    a, b = (json.loads(runs[k].read_text())["lines"] for k in ("a", "b"))
    for t, rates in d["types"].items():
        for name, r in rates.items():
            if r["diff"] is not None:
                assert r["a"] == pytest.approx(a[t][name], abs=1e-3) and r["b"] == pytest.approx(b[t][name], abs=1e-3)
                assert r["diff"] == pytest.approx(r["b"] - r["a"], abs=1e-3)
                lo, hi = r["interval"]
                assert lo <= hi
    # a 0.5 px rejection threshold rejects most noisy detections: lines are missed
    assert any(r["diff"] for rates in d["types"].values() for r in rates.values())
    assert "90 % interval of B-A" in capsys.readouterr().out
    # the raw fits do not depend on the backend's threshold: no difference there
    assert main([str(runs["a"]), str(runs["b"]), "--raw", "--json", str(j)]) == 0
    assert all(r["diff"] in (0.0, None) for rates in json.loads(j.read_text())["types"].values() for r in rates.values())


def test_bad_input_is_one_line_naming_the_file(runs, tmp_path, capsys):
    old = tmp_path / "old.json"
    d = json.loads(runs["a"].read_text())
    del d["frame_counts"]
    old.write_text(json.dumps(d))
    cases = (([str(runs["a"]), str(old)], "old.json: no field 'frame_counts'"),
             ([str(runs["a"]), str(runs["c"])], "field 'sequences'"),
             ([str(runs["a"])], "pairs"),
             ([str(runs["a"]), str(tmp_path / "none.json")], "none.json: cannot read"))
    for args, msg in cases:
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], (args, err)

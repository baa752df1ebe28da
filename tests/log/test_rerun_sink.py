"""Rerun sink (linemark/log/rerun_sink.py): `linemark run --rerun` on the toy sequence, read back with
rerun.chunk.RrdReader and compared with the JSON results."""

import json

import numpy as np
import pytest
from _linemark_toy import write_toy_sequence

from linemark.cli import main
from linemark.log.rerun_sink import entity_paths, read_scalars


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    root = tmp_path_factory.mktemp("rr")
    seq = write_toy_sequence(root / "toy", frames=12)
    rc = main(["run", str(seq), "--out", str(root / "out"), "--perception", "gt", "--rerun", str(root / "run.rrd"),
               "--no-progress"])
    assert rc == 0
    return root


def test_entities_mirror_the_transform_tree(run_out):
    paths = entity_paths(run_out / "run.rrd")
    for p in ("/world/ego", "/world/ego/cam_front", "/world/ego/lines/filtered", "/bev/image", "/bev/mask",
              "/bev/lines/raw", "/cameras/left/image", "/cameras/left/boxes"):
        assert p in paths, p


def test_logged_sigma_and_accepted_match_json(run_out):
    sc = read_scalars(run_out / "run.rrd")
    frames = [json.loads((run_out / "out" / "frames" / f"{i:06d}.json").read_text()) for i in range(12)]
    checked = 0
    for fr in frames:
        for ln in fr["raw_lines"]:
            if ln["track_id"] < 0 or ln["sigma"] is None:
                continue
            key = f"/plots/sigma/{ln['type']}_{ln['track_id']}"
            assert sc[key][fr["index"]] == pytest.approx(ln["sigma"], abs=1e-3)
            acc = sc[f"/plots/accepted/{ln['type']}_{ln['track_id']}"][fr["index"]]
            assert acc == (1.0 if ln["accepted"] else 0.0)
            checked += 1
    assert checked > 20


def test_errors_against_gt_with_and_without_filtering(run_out):
    sc = read_scalars(run_out / "run.rrd")
    raw = [k for k in sc if k.startswith("/plots/dC0/raw/lane_")]
    filt = [k for k in sc if k.startswith("/plots/dC1/filtered/lane_")]
    assert len(raw) == 2 and len(filt) == 2
    vals = np.array([v for k in raw for v in sc[k].values()])
    assert np.all(vals >= 0) and vals.max() < 0.05          # GT perception: slope errors are tiny
    assert len(sc[raw[0]]) >= 10                            # one value per frame on the frame timeline


def test_blueprint_is_written(run_out):
    from rerun.chunk import RrdReader
    r = RrdReader(str(run_out / "run.rrd"))
    assert len(r.blueprints()) == 1
    assert r.recordings()[0].application_id == "linemark_run"


def test_summary_json(run_out):
    s = json.loads((run_out / "out" / "summary.json").read_text())
    assert s["frames"] == 12 and s["perception"] == "gt" and s["filtering"] is True
    assert set(s["stage_ms_mean"]) >= {"stitch", "fitting", "backend", "publish"}

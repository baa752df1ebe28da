"""The network's outputs cached per frame (linemark/net/frame_cache.py, `linemark eval --perception-cache`)."""

from __future__ import annotations

import json

import pytest
from _linemark_toy import write_toy_sequence

from linemark.cli import main
from linemark.data.sequence import Sequence
from linemark.eval import evaluate_sequence, report_json
from linemark.pipeline import PipelineConfig

SCORED = ("lines", "lines_raw", "errors_common", "vehicles", "segmentation_iou", "failures")


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return write_toy_sequence(tmp_path_factory.mktemp("fc") / "toy", frames=5)


def _eval(seq, cache, reads=None, **cfg):
    ev = evaluate_sequence(Sequence.open(seq), PipelineConfig(**cfg), "net", progress=False, perception_cache=cache)
    assert ev.cache_reads == (None if cache is None else reads if reads is not None else ev.cache_reads)
    return report_json(ev)


def test_a_second_eval_reads_every_frame_back_and_scores_the_same(seq, tmp_path, capsys):
    cache = tmp_path / "cache"
    plain = _eval(seq, None)
    first = _eval(seq, cache, reads=(0, 5))
    files = sorted(cache.rglob("*.npz"))
    assert [f.name for f in files] == [f"{i:06d}.npz" for i in range(5)]
    second = _eval(seq, cache, reads=(5, 0))
    for k in SCORED:
        assert first[k] == plain[k] == second[k], k
    # the network's stage times are those of the run that inferred the frame (postprocess also holds the key-point
    # refiner's time, measured at every read: the refiner runs on the cached outputs)
    for k in ("preprocess", "inference"):
        assert second["stage_ms_mean"][k] == first["stage_ms_mean"][k] > 0
    assert second["stage_ms_mean"]["postprocess"] > 0


def test_another_score_threshold_is_another_folder_and_a_broken_file_is_inferred_again(seq, tmp_path, capsys):
    cache = tmp_path / "cache"
    _eval(seq, cache)
    _eval(seq, cache, score_threshold=0.5)
    folders = sorted(p.name for p in cache.glob("*/*"))
    assert len(folders) == 2 and folders[0].endswith("-argmax-s0.3") and folders[1].endswith("-argmax-s0.5")
    capsys.readouterr()
    broken = sorted(cache.glob("*/*-s0.3/000003.npz"))[0]
    broken.write_bytes(b"not a zip")
    again = _eval(seq, cache, reads=(4, 1))
    assert broken.stat().st_size > 100 and again["lines"] == _eval(seq, None)["lines"]


def test_cli_flag_and_refusal_for_ground_truth(seq, tmp_path, capsys):
    cache, j = tmp_path / "c", tmp_path / "e.json"
    assert main(["eval", str(seq), "--perception-cache", str(cache), "--set", "backend.meas_ref_length_m=0",
                 "--json", str(j), "--no-progress"]) == 0
    assert json.loads(j.read_text())["frames"] == 5 and len(list(cache.rglob("*.npz"))) == 5
    assert "perception cache" in capsys.readouterr().err   # the CLI says what the library counted
    assert main(["eval", str(seq), "--perception-cache", str(cache), "--no-progress"]) == 0
    assert "5 frames read, 0 inferred (toy)" in capsys.readouterr().err
    j2 = tmp_path / "gt.json"
    assert main(["eval", str(seq), "--perception", "gt", "--perception-cache", str(cache), "--json", str(j2),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "perception-cache" in err[0] and "'perception'" in err[0] and not j2.exists()


def test_a_frame_round_trips_exactly(tmp_path):
    import numpy as np

    from linemark.net.frame_cache import _load, _save
    from linemark.structures import VehicleBoxes
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 4, (60, 48), dtype=np.uint8)
    v = VehicleBoxes(rng.random((3, 4), dtype=np.float32) * 100, np.array([0.9, 0.5, 0.31], np.float32),
                     np.array([0, 2, 3], np.int8), track_id=np.array([-1, 4, 7]), parked=np.array([True, False, True]),
                     contact_uv=np.array([[1.5, 2.5], [np.nan, np.nan], [3.0, -4.0]], np.float32))
    _save(tmp_path / "f" / "000000.npz", labels, v, {"inference": 12.5, "postprocess": 1.25})
    masks, v2, t = _load(tmp_path / "f" / "000000.npz")
    assert masks.labels.dtype == np.uint8 and np.array_equal(masks.labels, labels)
    assert masks.probs.shape == (4, 60, 48) and np.array_equal(masks.probs.argmax(axis=0), labels)
    for k in ("boxes_xyxy", "scores", "camera", "track_id", "parked", "contact_uv"):
        a, b = getattr(v, k), getattr(v2, k)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k
    assert t == {"inference": 12.5, "postprocess": 1.25}

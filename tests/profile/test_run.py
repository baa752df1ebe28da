"""The measured profile of the real pipeline on a tiny generated sequence (slow: generation ~15 s)."""

from __future__ import annotations

import json

import pytest

from linemark.errors import LineMarkError


@pytest.fixture(scope="module")
def tiny_sequence(tmp_path_factory):
    synth = pytest.importorskip("linemark.data.synth")
    from linemark.geometry.bev import BevSpec

    out = tmp_path_factory.mktemp("seq") / "tiny"
    return synth.generate_sequence(out, 2, 0, image_size=(160, 120), bev_spec=BevSpec(120, 96, 0.15),
                                   progress=False)


@pytest.mark.slow
def test_measure_pipeline_every_stage(tiny_sequence):
    from linemark.profile.measure import STAGES
    from linemark.profile.run import measure_pipeline

    mp = measure_pipeline(None, frames=5, sequence=tiny_sequence, perception="gt", progress=False)
    assert mp.frames == 5  # cycles over the 2-frame sequence
    assert set(STAGES) <= set(mp.stages) and "total" in mp.stages
    for name in ("decode", "stitch", "fitting", "backend"):
        s = mp.stages[name]
        assert 0 < s.median_ms <= s.p95_ms <= s.max_ms
    assert mp.stages["total"].median_ms >= mp.stages["fitting"].median_ms
    assert mp.peak_rss_mb > 50


@pytest.mark.slow
def test_cli_measured_json(tiny_sequence, tmp_path, capsys):
    from test_command import run_cli

    out = tmp_path / "m.json"
    assert run_cli(["--sequence", str(tiny_sequence), "--perception", "gt", "--frames", "3", "--quiet",
                    "--json", str(out)]) == 0
    assert "median ms" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    st = doc["measured"]["stages"]
    assert st["stitch"]["n"] == 3 and {"median_ms", "p95_ms", "max_ms"} <= set(st["stitch"])
    assert doc["measured"]["peak_rss_mb"] > 0 and doc["simulated"] is None


def test_bad_sequence_is_a_user_error(tmp_path):
    from linemark.profile.run import measure_pipeline

    with pytest.raises(LineMarkError, match="not a sequence folder"):
        measure_pipeline(None, frames=2, sequence=tmp_path / "nope", perception="gt", progress=False)

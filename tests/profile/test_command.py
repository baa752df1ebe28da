"""``linemark profile``: tables, the JSON the studio reads, bad input."""

from __future__ import annotations

import argparse
import json

import pytest
from _graphs import tiny_net

from linemark.commands import profile as cmd
from linemark.errors import LineMarkError
from linemark.profile import SIM_LABEL


def run_cli(argv):
    parser = argparse.ArgumentParser()
    cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["profile", *argv])
    return cmd.run(args)


def test_sim_only_table_and_json(tmp_path, capsys):
    model = tmp_path / "tiny.onnx"
    tiny_net(model)
    out, md = tmp_path / "p.json", tmp_path / "p.md"
    assert run_cli(["--no-measure", "--sim", "820a", "--configs", str(model), "--json", str(out), "--quiet",
                    "--markdown", str(md)]) == 0
    assert "**detection ms** (paper 27.3)" in md.read_text() and SIM_LABEL in md.read_text()
    text = capsys.readouterr().out
    assert SIM_LABEL in text and "detection ms" in text and "sv_encoder" in text
    doc = json.loads(out.read_text())
    assert doc["schema"] == "linemark.profile/1" and doc["measured"] is None
    sim = doc["simulated"]
    assert sim["label"] == SIM_LABEL and sim["reference"]["paper_detection_ms"] == 27.3
    cfg = sim["configs"]["tiny"]
    assert cfg["label"] == SIM_LABEL
    assert set(cfg["stages"]) >= {"decode", "stitch", "preprocess", "inference", "fitting", "backend", "publish"}
    assert cfg["blocks"]["sv_encoder"]["ms"] > 0 and cfg["fisheye_size"] == [48, 32] and cfg["bev_size"] == [24, 20]
    assert {c["key"] for c in sim["constants"]} >= {"gpu_dense_efficiency", "dram_bw_Bps"}
    assert cfg["source"] == "tiny.onnx" and str(tmp_path) not in out.read_text()  # no folder of this machine


def test_portable_source_names_shipped_models_relative_to_the_package(tmp_path):
    from pathlib import Path

    import linemark
    from linemark.profile.report import portable_source

    shipped = Path(linemark.__file__).parent / "models" / "small.onnx"
    assert portable_source(str(shipped)) == "linemark/models/small.onnx"
    assert portable_source(str(tmp_path / "cache" / "paper-1234.onnx")) == "paper-1234.onnx"


def test_constants_table(capsys):
    assert run_cli(["--constants"]) == 0
    assert "| `hvx_clock_hz` |" in capsys.readouterr().out


def test_not_onnx_is_a_user_error(tmp_path):
    bad = tmp_path / "notes.onnx"
    bad.write_text("hello")
    with pytest.raises(LineMarkError, match=r"notes\.onnx: not an ONNX model"):
        run_cli(["--no-measure", "--sim", "820a", "--configs", str(bad), "--quiet"])


def test_dynamic_shapes_warn_per_node_and_still_report(tmp_path, capsys):
    model = tmp_path / "dyn.onnx"
    tiny_net(model, dynamic=True)
    assert run_cli(["--no-measure", "--sim", "820a", "--configs", str(model), "--quiet",
                    "--input-shape", "bev=1x3x24x20"]) == 0
    cap = capsys.readouterr()
    assert "warning: node '/sv_encoder/conv/Conv' (Conv)" in cap.err
    assert "/bev_encoder" not in cap.err  # the rest was counted
    assert "bev_encoder" in cap.out
    assert "no fixed-size 'fisheye'" in cap.err


def test_dynamic_shapes_fixed_with_input_shape(tmp_path, capsys):
    model = tmp_path / "dyn.onnx"
    tiny_net(model, dynamic=True)
    run_cli(["--no-measure", "--sim", "820a", "--configs", str(model), "--quiet",
             "--input-shape", "fisheye=4x3x32x48"])
    assert "warning" not in capsys.readouterr().err


def test_bad_option_values():
    with pytest.raises(LineMarkError, match="--input-shape"):
        run_cli(["--no-measure", "--sim", "820a", "--input-shape", "fisheye=4xAx3"])
    with pytest.raises(LineMarkError, match="KEY=NUMBER"):
        run_cli(["--no-measure", "--sim", "820a", "--set", "dram_efficiency"])
    with pytest.raises(LineMarkError, match="nothing to do"):
        run_cli(["--no-measure"])


def test_config_without_torch_is_skipped_with_a_warning(tmp_path, capsys, monkeypatch):
    from linemark.profile import graphs

    def no_torch(name, progress=True):
        raise graphs.ExportUnavailable(f"config '{name}': exporting it for counting needs torch")

    model = tmp_path / "tiny.onnx"
    tiny_net(model)
    real = graphs.resolve_graph
    monkeypatch.setattr(graphs, "resolve_graph",
                        lambda n, progress=True: no_torch(n) if n == "paper" else real(n, progress))
    assert run_cli(["--no-measure", "--sim", "820a", "--configs", f"paper,{model}", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "config 'paper': exporting it for counting needs torch; skipped" in cap.err
    assert "tiny" in cap.out

"""Resolving a configuration to an ONNX graph; weight stripping keeps the count."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from _graphs import tiny_net
from onnx import helper, numpy_helper

from linemark.errors import ConfigError, ModelError
from linemark.profile.graphs import _strip_weights, input_sizes, resolve_graph
from linemark.profile.opcount import count_model


def test_input_sizes_from_graph_inputs():
    assert input_sizes(tiny_net()) == ((48, 32), (24, 20))
    assert input_sizes(tiny_net(dynamic=True)) == (None, (24, 20))


def test_resolve_path_and_errors(tmp_path):
    p = tmp_path / "net.onnx"
    tiny_net(p)
    src = resolve_graph(str(p))
    assert src.name == "net" and src.fisheye_size == (48, 32) and not src.exported
    with pytest.raises(ConfigError, match="unknown network config 'huge'"):
        resolve_graph("huge")
    with pytest.raises(ModelError, match="not found"):
        resolve_graph(str(tmp_path / "missing.onnx"))


def test_stripped_weights_count_the_same(tmp_path):
    m = tiny_net()
    big = numpy_helper.from_array(np.ones((64, 3, 3, 3), np.float32), "w1")  # > 1 KiB: goes external
    m.graph.initializer[0].CopyFrom(big)
    m.graph.node[0].CopyFrom(helper.make_node("Conv", ["fisheye", "w1"], ["f1"], pads=[1, 1, 1, 1],
                                              name="/sv_encoder/conv/Conv"))
    p = tmp_path / "w.onnx"
    onnx.save(m, str(p))
    before = count_model(p)
    _strip_weights(p)
    after = count_model(p)
    assert p.stat().st_size < 4000 and not list(tmp_path.glob("*.weights"))
    assert after.total_macs == before.total_macs == 4 * 64 * 32 * 48 * 27 + 4 * 24 * 20 * 3
    assert after.total_weight_bytes == before.total_weight_bytes

"""Roofline per node: compute- vs memory-bound, precision scaling, launch overhead."""

from __future__ import annotations

import pytest

from linemark.profile.opcount import GraphCount, NodeCount
from linemark.profile.platforms import get_platform
from linemark.profile.roofline import compute_units, node_time, simulate_graph

P = get_platform("820a")


def _node(macs=0, other=0, rd=0, wr=0, kernel=True, itemsize=4, op="Conv", scope=("enc",)):
    return NodeCount("n", op, scope, macs, other, rd, wr, 0, kernel, itemsize)


def test_unit_peaks_from_constants():
    u = compute_units(P)
    assert u["gpu-fp32"].peak_ops == 500e9
    assert u["gpu-fp16"].peak_ops == 1000e9
    assert u["dsp-int8"].peak_ops == pytest.approx(2 * 256 * 2 * 500e6)
    assert u["gpu-fp32"].bandwidth_Bps == pytest.approx(29.8e9 * 0.6)


def test_compute_bound_conv_by_hand():
    u = compute_units(P)["gpu-fp32"]
    t = node_time(_node(macs=1e9, rd=1e6, wr=1e6), u)
    # 2 GFLOP at 500 GFLOPS x 0.15 = 26.67 ms; 2 MB at 17.88 GB/s = 0.11 ms
    assert t.compute_s == pytest.approx(2e9 / 75e9)
    assert t.memory_s == pytest.approx(2e6 / (29.8e9 * 0.6))
    assert t.bound == "compute"
    assert t.total_s == pytest.approx(t.compute_s + 20e-6)


def test_memory_bound_elementwise_and_precision_scaling():
    units = compute_units(P)
    n = _node(other=1e6, rd=4e6, wr=4e6, op="Add")
    t32, t16, t8 = (node_time(n, units[k]) for k in ("gpu-fp32", "gpu-fp16", "dsp-int8"))
    assert t32.bound == "memory"
    assert t16.memory_s == pytest.approx(t32.memory_s / 2)
    assert t8.memory_s == pytest.approx(t32.memory_s / 4)


def test_views_cost_nothing_and_graph_sums():
    u = compute_units(P)["gpu-fp16"]
    nodes = (_node(macs=1e8, rd=1e5, wr=1e5, scope=("a",)), _node(kernel=False, op="Reshape", scope=("b",)),
             _node(other=1e5, rd=4e5, wr=4e5, op="Relu", scope=("a",)))
    g = simulate_graph(GraphCount("g", nodes, {}), u)
    assert g.kernels == 2
    assert g.nodes[1].total_s == 0
    assert g.total_s == pytest.approx(sum(t.total_s for t in g.nodes) + u.inference_overhead_s)
    assert set(g.by("block")) == {"a", "b"} and g.by("block")["b"] == 0
    assert sum(g.bound_share().values()) == pytest.approx(1.0)

"""Whole-pipeline simulation: stage models by hand, comparisons with the paper in the output."""

from __future__ import annotations

import pytest
from _graphs import tiny_macs, tiny_net

from linemark.profile.opcount import GraphCount, NodeCount, count_model
from linemark.profile.platforms import get_platform
from linemark.profile.simulate import simulate_pipeline

P = get_platform("820a")
BW = 29.8e9 * 0.6


def _sim(gc, unit="gpu-fp16", cpu=None, **kw):
    return simulate_pipeline(gc, P, unit, config="t", fisheye_size=(48, 32), bev_size=(24, 20),
                             measured_cpu_ms=cpu, **kw)


def test_stage_models_by_hand():
    gc = count_model(tiny_net())
    s = _sim(gc, cpu={"fitting": 2.0, "backend": 1.0, "postprocess": 0.5, "publish": 0.1})
    assert gc.total_macs == tiny_macs()
    cam = 4 * 1280 * 960
    assert s.stage_ms("decode") == pytest.approx(cam * 4.5 / BW * 1e3)
    assert s.stage_ms("stitch") == pytest.approx(24 * 20 * (6 + 4 * 3 * 2 + 3) / BW * 1e3)
    assert s.stage_ms("fitting") == pytest.approx(6.0)  # 2 ms x host_to_kryo_slowdown 3
    assert s.stage_ms("inference") == pytest.approx(s.graph.total_s * 1e3)
    det = sum(s.stage_ms(k) for k in ("preprocess", "inference", "postprocess", "fitting", "backend"))
    assert s.detection_ms == pytest.approx(det)
    assert s.total_ms == pytest.approx(det + s.stage_ms("decode") + s.stage_ms("stitch") + s.stage_ms("publish"))
    assert set(s.inference_ms_by_unit) == {"gpu-fp32", "gpu-fp16", "dsp-int8"}


def test_cpu_stages_without_measurement_are_marked():
    s = _sim(count_model(tiny_net()))
    fit = next(st for st in s.stages if st.name == "fitting")
    assert fit.ms is None and "not measured" in fit.model


def _huge(macs):
    n = NodeCount("big", "Conv", ("sv_encoder",), macs, 0, 10**8, 10**8, 10**7, True, 4)
    return GraphCount("huge", (n,), {})


def test_explains_a_configuration_that_cannot_fit():
    s = _sim(_huge(600 * 10**9), cpu={})
    text = "\n".join(s.notes)
    assert "cannot have run this configuration" in text
    assert "1000 ms" in text  # 1200 G ops at 1.2 TOPS
    assert "inputs scaled by" in text and "per side" in text
    assert "does not close the gap" in text


def test_small_work_fits_budget_note():
    s = _sim(count_model(tiny_net()), cpu={"fitting": 1.0})
    assert any("Fits the 60 ms budget" in n for n in s.notes)


def test_efficiency_is_a_parameter_not_a_fit():
    gc = _huge(10**9)
    fast = simulate_pipeline(gc, P.with_overrides({"gpu_dense_efficiency": 0.3}), "gpu-fp32", config="t",
                             fisheye_size=(48, 32), bev_size=(24, 20))
    slow = _sim(gc, unit="gpu-fp32")
    assert fast.stage_ms("inference") < slow.stage_ms("inference")


def test_sensitivity_to_efficiency_is_reported():
    s = _sim(_huge(600 * 10**9), unit="gpu-fp32")
    # compute bound: doubling the efficiency halves the compute part
    assert s.inference_ms_eff_x2 == pytest.approx(s.stage_ms("inference") / 2, rel=0.01)
    assert any(n.startswith("Sensitivity") for n in s.notes)


def test_cpu_stages_over_the_detection_time_are_called_out():
    s = _sim(_huge(600 * 10**9), cpu={"fitting": 20.0})  # 60 ms on Kryo
    text = "\n".join(s.notes)
    assert "The CPU stages alone" in text and "network is given all 27.3 ms" in text
    assert "To fit 27.3 ms" in text


def test_network_slightly_over_its_share_is_not_called_a_fit():
    s = _sim(_huge(int(2.5 * 10**9)), unit="gpu-fp16")  # ~34 ms inference > 27.3 - other stages
    text = "\n".join(s.notes)
    assert "fits the" not in text and "per side would fit" in text


def test_contention_share_scales_cpu_stages():
    gc = count_model(tiny_net())
    s = _sim(gc, cpu={"fitting": 10.0}, cpu_share=0.25)
    assert s.stage_ms("fitting") == pytest.approx(10.0 * 0.25 * 3)
    assert "contention removed" in next(st.model for st in s.stages if st.name == "fitting")
    assert _sim(gc, cpu={"fitting": 10.0}, cpu_share=float("nan")).stage_ms("fitting") == pytest.approx(30.0)

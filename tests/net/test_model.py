from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from linemark.net.model import build_model, count_parameters  # noqa: E402
from linemark.net.model.decoders import BoundaryAwareAttention  # noqa: E402
from linemark.net.model.graph_transformer import GraphTransformer, GraphTransformerBlock  # noqa: E402
from linemark.net.registry import get_config  # noqa: E402


def _inputs(cfg, frames=1):
    W, H = cfg.fisheye_size
    bh, bw = cfg.bev_size
    return torch.randn(4 * frames, 3, H, W), torch.randn(frames, 3, bh, bw)


@pytest.mark.parametrize("name", ["nano", "small"])
def test_output_shapes(name):
    cfg = get_config(name)
    m = build_model(cfg).eval()
    with torch.no_grad():
        o = m(*_inputs(cfg, frames=2))
    W, H = cfg.fisheye_size
    bh, bw = cfg.bev_size
    assert o["seg"].shape == (2, 4, bh, bw)
    assert o["hm"].shape == (8, 1, H // 4, W // 4)
    assert o["off"].shape == o["wh"].shape == (8, 2, H // 4, W // 4)


def test_separable_segmentation_stages_are_depthwise_and_keep_the_shapes():
    from dataclasses import replace

    cfg = replace(get_config("nano"), seg_fullres="separable")
    m = build_model(cfg).eval()
    dw = [c for c in m.seg_head.up1.modules() if isinstance(c, torch.nn.Conv2d) and c.groups > 1]
    assert len(dw) == 1 and dw[0].groups == dw[0].in_channels and dw[0].kernel_size == (3, 3)
    with torch.no_grad():
        o = m(*_inputs(cfg))
    assert o["seg"].shape == (1, 4, *cfg.bev_size)
    assert count_parameters(m.seg_head) < count_parameters(build_model(get_config("nano")).seg_head)


def test_small_size_budget():
    n = count_parameters(build_model(get_config("small")))
    assert 2.5e6 < n < 5e6  # ~3.7 M: 15 MB of fp32 ONNX, under the 20 MB limit


def test_single_task_heads():
    cfg = get_config("nano")
    with torch.no_grad():
        assert set(build_model(cfg.with_tasks(("seg",))).eval()(*_inputs(cfg))) == {"seg"}
        assert set(build_model(cfg.with_tasks(("det",))).eval()(*_inputs(cfg))) == {"hm", "off", "wh", "kp"}


def test_views_share_weights_and_frames_are_independent():
    cfg = get_config("nano")
    m = build_model(cfg).eval()
    f, b = _inputs(cfg, frames=2)
    with torch.no_grad():
        both = m(f, b)
        one = m(f[4:], b[1:])
    torch.testing.assert_close(both["seg"][1:], one["seg"], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(both["hm"][4:], one["hm"], atol=1e-5, rtol=1e-4)


def test_graph_transformer_pyramid_and_global_relation_reaches_far():
    gt = GraphTransformer(16, (1, 1, 1, 1)).eval()
    x = torch.randn(1, 3, 120, 96)
    outs = gt(x)
    assert [o.shape[1] for o in outs] == [16, 32, 64, 128]
    assert [tuple(o.shape[2:]) for o in outs] == [(30, 24), (15, 12), (8, 6), (4, 3)]
    blk = GraphTransformerBlock(16, window=7, reduce=2, mlp_ratio=2).eval()
    z = torch.randn(1, 28, 28, 16)
    z2 = z.clone()
    z2[0, 27, 27, 0] += 5.0  # change one patch in the last window (one channel: LayerNorm drops a shift)
    with torch.no_grad():
        d = (blk(z) - blk(z2)).abs()[0, :7, :7].amax()
    assert d > 1e-4  # the first window sees it through the global relation


def test_boundary_attention_is_a_gate():
    a = BoundaryAwareAttention(8).eval()
    x = torch.rand(1, 8, 10, 10)
    with torch.no_grad():
        y = a(x)
    assert y.shape == x.shape and (y <= x + 1e-6).all() and (y >= 0).all()


@pytest.mark.parametrize(("heatmap", "own_conv"), [(False, False), (True, False), (True, True)])
def test_fused_vehicle_head_gives_the_trained_heads_outputs_from_two_convs(heatmap, own_conv):
    from linemark.net.model.decoders import CenterNetHead, FusedCenterNetHead

    torch.manual_seed(0)
    head = CenterNetHead(20, 8, heatmap, own_conv).eval()
    for p in head.parameters():          # no zero biases or a shared init that could hide a wrong block
        torch.nn.init.normal_(p, 0.0, 0.3)
    fused = FusedCenterNetHead(head).eval()
    assert sum(isinstance(m, torch.nn.Conv2d) for m in fused.modules()) == 2
    assert fused.conv.out_channels == (16 if own_conv else 8)
    x = torch.randn(4, 20, 12, 16)
    with torch.no_grad():
        ref, got = head(x), fused(x)
    assert list(got) == list(ref)
    for k in ref:
        assert got[k].shape == ref[k].shape
        torch.testing.assert_close(got[k], ref[k], atol=1e-5, rtol=1e-5)

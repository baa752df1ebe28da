"""The ONNX op counter against an independent count: torch.utils.flop_counter.FlopCounterMode.

FlopCounterMode counts 2 FLOPs per multiply-accumulate of conv / matmul / attention and nothing else,
so ``2 * GraphCount.total_macs`` must match its total (issue 6: within 2% on the real configs).
"""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
from torch import nn  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from linemark.profile.opcount import count_model  # noqa: E402


def torch_flops(model, *inputs) -> int:
    with torch.no_grad(), FlopCounterMode(display=False) as fc:
        model(*inputs)
    return fc.get_total_flops()


def onnx_macs(model, inputs, path) -> int:
    with torch.no_grad():
        torch.onnx.export(model, inputs, str(path), dynamo=False, opset_version=17)
    gc = count_model(path)
    assert gc.issues == [], gc.issues
    return gc.total_macs


class Mixed(nn.Module):
    """Conv, grouped conv, transposed conv, linear, batched matmul, attention, resize, pooling."""

    def __init__(self):
        super().__init__()
        self.c1 = nn.Conv2d(3, 16, 3, 2, 1)
        self.dw = nn.Conv2d(16, 16, 3, 1, 1, groups=16)
        self.up = nn.ConvTranspose2d(16, 8, 2, 2)
        self.fc = nn.Linear(8, 12)
        self.qkv = nn.Linear(12, 36)

    def forward(self, x):
        y = torch.relu(self.dw(self.c1(x)))
        y = nn.functional.max_pool2d(self.up(y), 2)
        t = self.fc(y.flatten(2).transpose(1, 2))  # (B, N, 12)
        q, k, v = self.qkv(t).reshape(t.shape[0], -1, 3, 3, 4).permute(2, 0, 3, 1, 4)  # 3 heads of 4
        # explicit attention: FlopCounterMode does not see the CPU fused SDPA / MHA fast-path kernels
        a = (torch.softmax(q @ k.transpose(-1, -2) * 0.5, -1) @ v).transpose(1, 2).reshape(t.shape)
        g = t.transpose(1, 2) @ a  # (B, 12, 12)
        return nn.functional.interpolate(y, scale_factor=2.0, mode="bilinear"), g


def test_mixed_model_matches_flopcounter(tmp_path):
    m = Mixed().eval()
    x = torch.randn(2, 3, 32, 24)
    ref = torch_flops(m, x)
    assert 2 * onnx_macs(m, (x,), tmp_path / "mixed.onnx") == pytest.approx(ref, rel=0.02)


def _real_config(name, tmp_path):
    registry = pytest.importorskip("linemark.net.registry")
    lmn = pytest.importorskip("linemark.net.model.linemarknet")
    from linemark.profile.graphs import export_config

    cfg = registry.get_config(name)
    W, H = cfg.fisheye_size
    bh, bw = cfg.bev_size
    with torch.device("meta"):  # count without computing
        meta = lmn.build_model(cfg).eval()
        ref = torch_flops(meta, torch.zeros(4, 3, H, W), torch.zeros(1, 3, bh, bw))
    gc = count_model(export_config(name, out_dir=tmp_path, progress=False))
    assert gc.issues == [], gc.issues[:3]
    return 2 * gc.total_macs, ref


@pytest.mark.parametrize("name", ["nano", "small"])
def test_real_configs_within_2_percent(name, tmp_path):
    ours, ref = _real_config(name, tmp_path)
    assert ours == pytest.approx(ref, rel=0.02)


@pytest.mark.slow
def test_paper_config_within_2_percent(tmp_path):
    ours, ref = _real_config("paper", tmp_path)  # ~555 GMAC; full-size export takes ~30 s
    assert ours == pytest.approx(ref, rel=0.02)
    assert 450e9 < ours / 2 < 700e9  # "roughly 600 GMAC per frame"

"""Reading an exported LineMarkNet back into trainable weights (linemark/net/onnx_import.py) and fine-tuning them."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

from linemark.errors import ConfigError, ModelError  # noqa: E402
from linemark.net.dataset import LineMarkDataset  # noqa: E402
from linemark.net.export import ExportWrapper, export_onnx  # noqa: E402
from linemark.net.model import build_model  # noqa: E402
from linemark.net.model.decoders import FusedCenterNetHead  # noqa: E402
from linemark.net.onnx_import import import_onnx, main, write_checkpoint  # noqa: E402
from linemark.net.registry import get_config  # noqa: E402
from linemark.net.train import TrainOptions, fit  # noqa: E402

SHIPPED = Path(__file__).resolve().parents[2] / "linemark" / "models" / "small.onnx"


def _trained_like(cfg, seed=0):
    """A model with random weights and random batch-norm statistics (not identities: folding them matters), every
    tensor distinct, as after training (the exporter merges equal tensors of an untrained one)."""
    torch.manual_seed(seed)
    model = build_model(cfg)
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.05)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.3)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.bias.data.copy_(torch.randn(m.num_features, generator=g) * 0.1)
    return model.eval()


def _outputs_vs_file(model, onnx_path, seed=3):
    cfg = model.config
    W, H = cfg.fisheye_size
    rng = np.random.default_rng(seed)
    f = rng.standard_normal((4, 3, H, W), dtype=np.float32)
    b = rng.standard_normal((1, 3, *cfg.bev_size), dtype=np.float32)
    got = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"]).run(None, {"fisheye": f, "bev": b})
    with torch.no_grad():
        ref = ExportWrapper(model.eval())(torch.from_numpy(f), torch.from_numpy(b))
    return max(float(np.abs(a - r.numpy()).max()) for a, r in zip(got, ref, strict=True))


@pytest.mark.parametrize("contact_heatmap", [False, True])
def test_an_exported_model_reads_back_to_the_same_function(tmp_path, contact_heatmap):
    cfg = replace(get_config("nano"), contact_heatmap=contact_heatmap, contact_own_conv=contact_heatmap)
    src = _trained_like(cfg)
    export_onnx(src, tmp_path / "m.onnx")
    imp = import_onnx(tmp_path / "m.onnx")
    assert imp.config == cfg and imp.folded_norms > 0
    assert imp.max_abs_diff <= 1e-5
    # the torch graph itself computes the file's function (not only its re-export)
    assert _outputs_vs_file(imp.model, tmp_path / "m.onnx") <= 1e-4
    # every weight of the source that the graph uses came back (a batch norm's folded into its conv)
    got = imp.model.state_dict()
    for k, v in src.state_dict().items():
        if v.is_floating_point() and v.dim() > 1 and not any(k.startswith(u + ".") for u in imp.unused):
            a, b = v.reshape(len(v), -1), got[k].reshape(len(v), -1)     # per output channel (a norm scales each)
            if a.shape[1] > 1:
                a, b = a - a.mean(1, keepdim=True), b - b.mean(1, keepdim=True)
                r = (a * b).sum(1) / (a.norm(dim=1) * b.norm(dim=1))
                assert float(r.abs().min()) > 0.999, k


def test_the_shipped_model_reads_back(tmp_path):
    imp = import_onnx(SHIPPED)
    assert imp.config.name == "small" and imp.max_abs_diff <= 1e-5
    assert _outputs_vs_file(imp.model, SHIPPED) <= 1e-4
    assert main([str(SHIPPED), "--out", str(tmp_path / "small.pt")]) == 0
    ck = torch.load(tmp_path / "small.pt", weights_only=False)
    assert ck["folded_norms"] == imp.folded_norms and ck["config"]["name"] == "small"


def test_unfuse_inverts_the_fused_head():
    cfg = replace(get_config("nano"), contact_heatmap=True, contact_own_conv=True)
    a, b = _trained_like(cfg, 0), _trained_like(cfg, 5)
    FusedCenterNetHead(a.det_head).unfuse(b.det_head)
    sa, sb = a.det_head.state_dict(), b.det_head.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_another_graph_an_untrained_model_or_a_missing_file_is_refused(tmp_path):
    export_onnx(build_model(get_config("nano")).eval(), tmp_path / "fresh.onnx", check=False)
    with pytest.raises(ModelError, match=r"fresh.onnx: some of its weights are shared copies"):
        import_onnx(tmp_path / "fresh.onnx")
    export_onnx(_trained_like(get_config("nano")), tmp_path / "m.onnx", check=False)
    side = json.loads((tmp_path / "m.json").read_text())
    side["config"]["head_ch"] = side["config"]["head_ch"] * 2        # the sidecar claims another graph
    (tmp_path / "m.json").write_text(json.dumps(side))
    with pytest.raises(ModelError, match=r"m.onnx: its graph is not the one this code exports"):
        import_onnx(tmp_path / "m.onnx")
    with pytest.raises(ModelError, match=r"nothing.onnx: no such model file"):
        import_onnx(tmp_path / "nothing.onnx")
    assert main([str(tmp_path / "m.onnx"), "--out", str(tmp_path / "x.pt")]) == 2
    assert not (tmp_path / "x.pt").exists()


def test_a_fine_tune_from_an_onnx_file_keeps_its_batch_norms_frozen(fake_cache, tmp_path):
    cfg = get_config("nano")
    export_onnx(_trained_like(cfg), tmp_path / "m.onnx", check=False)
    imported = import_onnx(tmp_path / "m.onnx").model.state_dict()
    tr, va = LineMarkDataset([fake_cache], cfg, augment=False), LineMarkDataset([fake_cache], cfg)
    opts = TrainOptions(config="nano", out=str(tmp_path / "ft"), minutes=5, steps=2, log_every=1,
                        init=str(tmp_path / "m.onnx"), lr=0.0)
    with pytest.raises(ConfigError, match=r"m.onnx: field 'init': its batch norms were folded"):
        fit(opts, cfg, tr, va, progress=False)
    fit(replace(opts, freeze_bn=True), cfg, tr, va, progress=False)
    ck = torch.load(tmp_path / "ft" / "ckpt" / "final.pt", weights_only=False)
    assert ck["state"]["step"] == 2 and ck["options"]["freeze_bn"] is True
    # lr 0 and frozen norms: nothing moves, not even the running statistics (a plain fine-tune moves those)
    moved = max(float((ck["model"][k].float() - imported[k].float()).abs().max()) for k in imported
                if imported[k].is_floating_point())
    assert moved == 0.0
    # the same weights through a written checkpoint
    from linemark.net.onnx_import import ImportedModel
    p = write_checkpoint(ImportedModel(build_model(cfg).eval(), cfg, 0.0, 3), tmp_path / "c.pt", "x")
    from linemark.net.train import _init_weights
    assert _init_weights(str(p), cfg)[1] is True

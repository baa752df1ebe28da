from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

from linemark.net.export import export_onnx, load_checkpoint  # noqa: E402
from linemark.net.model import build_model  # noqa: E402
from linemark.net.registry import get_config  # noqa: E402


def _perturb_bn(model):
    # random BN statistics so the parity check is not trivially about identity BNs
    g = torch.Generator().manual_seed(1)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
    return model


def test_onnxruntime_matches_torch(tmp_path):
    torch.manual_seed(0)
    model = _perturb_bn(build_model(get_config("nano"))).eval()
    res = export_onnx(model, tmp_path / "nano.onnx")
    assert res["max_abs_diff"] <= 1e-4
    # independent check on another input, through the exported file only
    sess = ort.InferenceSession(str(tmp_path / "nano.onnx"), providers=["CPUExecutionProvider"])
    opset = [o.version for o in __import__("onnx").load(str(tmp_path / "nano.onnx")).opset_import if o.domain in ("", "ai.onnx")]
    assert opset[0] >= 17
    cfg = model.config
    W, H = cfg.fisheye_size
    f = torch.rand(4, 3, H, W) * 4 - 2
    b = torch.rand(1, 3, *cfg.bev_size) * 4 - 2
    got = sess.run(None, {"fisheye": f.numpy(), "bev": b.numpy()})
    with torch.no_grad():
        o = model(f, b)
    ref = [torch.softmax(o["seg"], 1), torch.sigmoid(o["hm"]), o["off"], o["wh"], o["kp"]]
    assert len(got) == len(ref)
    for a, r in zip(got, ref, strict=True):
        assert np.abs(a - r.numpy()).max() <= 1e-4
    side = json.loads((tmp_path / "nano.json").read_text())
    assert side["inputs"] == {"fisheye": [4, 3, H, W], "bev": [1, 3, *cfg.bev_size]}
    assert side["config"]["name"] == "nano"


def test_single_task_export(tmp_path):
    model = build_model(get_config("nano").with_tasks(("det",))).eval()
    export_onnx(model, tmp_path / "det.onnx")
    sess = ort.InferenceSession(str(tmp_path / "det.onnx"), providers=["CPUExecutionProvider"])
    assert [o.name for o in sess.get_outputs()] == ["heatmap", "offset", "wh", "contact"]


@pytest.mark.parametrize("own_conv", [False, True])
def test_contact_heatmap_export_matches_torch(tmp_path, own_conv):
    from dataclasses import replace

    torch.manual_seed(0)
    model = _perturb_bn(build_model(replace(get_config("nano"), contact_heatmap=True, contact_own_conv=own_conv))).eval()
    assert (model.det_head.kp_conv is not None) == own_conv
    res = export_onnx(model, tmp_path / "kp.onnx")
    assert res["max_abs_diff"] <= 1e-4
    sess = ort.InferenceSession(str(tmp_path / "kp.onnx"), providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    assert names == ["seg_probs", "heatmap", "offset", "wh", "contact", "kp_heatmap", "kp_offset"]
    side_cfg = json.loads((tmp_path / "kp.json").read_text())["config"]
    assert side_cfg["contact_heatmap"] is True and side_cfg["contact_own_conv"] is own_conv
    # the sidecar's config rebuilds the same model: the runtime decodes the new outputs
    from linemark.net.runtime import LineMarkRuntime

    rt = LineMarkRuntime.load(tmp_path / "kp.onnx")
    W, H = model.config.fisheye_size
    bh, bw = model.config.bev_size
    rng = np.random.default_rng(0)
    views = [rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(4)]
    bev_img = rng.integers(0, 255, (bh, bw, 3), dtype=np.uint8)
    out = rt.infer(views, bev_img, score_threshold=0.0, top_k=3)
    assert len(out.vehicles) == 12 and np.isfinite(out.vehicles.contact_uv).all()
    rt.snap_contacts = False     # the ablation: the regressed points, the same boxes
    raw = rt.infer(views, bev_img, score_threshold=0.0, top_k=3)
    np.testing.assert_array_equal(raw.vehicles.boxes_xyxy, out.vehicles.boxes_xyxy)


def test_bad_checkpoint_is_a_model_error(tmp_path):
    from linemark.errors import ModelError
    p = tmp_path / "bad.pt"
    p.write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match="bad.pt"):
        load_checkpoint(p)
    with pytest.raises(ModelError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")

"""ONNX export of LineMarkNet (``linemark export``) with an onnxruntime-vs-torch parity check.

The exported graph takes normalised tensors ``fisheye [4, 3, Hs, Ws]`` and ``bev [1, 3, Hb, Wb]`` and
returns ``seg_probs [1, C, Hb, Wb]`` (softmax), ``heatmap [4, 1, h, w]`` (sigmoid), ``offset`` and ``wh``
``[4, 2, h, w]``, ``contact [4, 2, h, w]`` and, with the contact heatmap, ``kp_heatmap [4, 1, h, w]``
(sigmoid) and ``kp_offset [4, 2, h, w]`` (heads of the config's tasks only). Opset 17 (>= 17 required for LayerNormalization).
"""

from __future__ import annotations

import copy
import os
import pickle
import platform
import warnings
from pathlib import Path

import numpy as np
import torch

from linemark.errors import ModelError
from linemark.net.model import LineMarkNet, build_model, count_parameters
from linemark.net.model.decoders import FusedCenterNetHead
from linemark.net.registry import NetConfig, get_config
from linemark.net.sidecar import write_sidecar

OPSET = 17


def channel_softmax(x: torch.Tensor) -> torch.Tensor:
    """Softmax over dim 1 written out as max/exp/sum: onnxruntime's Softmax on a non-last axis of
    ``[1, C, H, W]`` transposes and took 3.6 ms of ``small``'s 39 ms; the elementwise form takes a fraction."""
    e = torch.exp(x - x.amax(1, keepdim=True))
    return e / e.sum(1, keepdim=True)


class ExportWrapper(torch.nn.Module):
    """Adds the output activations and fixes the output order/names."""

    def __init__(self, model: LineMarkNet) -> None:
        super().__init__()
        self.model = model
        self.names = (["seg_probs"] if model.seg_head is not None else []) + \
                     (["heatmap", "offset", "wh", "contact"] if model.det_head is not None else []) + \
                     (["kp_heatmap", "kp_offset"] if model.det_head is not None and model.config.contact_heatmap else [])

    def forward(self, fisheye: torch.Tensor, bev: torch.Tensor):
        o = self.model(fisheye, bev)
        res = []
        if "seg" in o:
            res.append(channel_softmax(o["seg"]))
        if "hm" in o:
            res += [torch.sigmoid(o["hm"]), o["off"], o["wh"], o["kp"]]
        if "kp_hm" in o:
            res += [torch.sigmoid(o["kp_hm"]), o["kp_off"]]
        return tuple(res)


def load_checkpoint(path: str | os.PathLike) -> tuple[LineMarkNet, dict]:
    """Model (eval mode) and the raw checkpoint dict of a training checkpoint."""
    p = Path(path)
    try:
        ck = torch.load(p, map_location="cpu", weights_only=False)
        cfg = NetConfig.from_dict(ck["config"], str(p))
        model = build_model(cfg)
        model.load_state_dict(ck["model"])
    except FileNotFoundError:
        raise ModelError(f"{p}: checkpoint not found") from None
    except (KeyError, RuntimeError, EOFError, ValueError, TypeError, pickle.UnpicklingError) as exc:
        raise ModelError(f"{p}: not a LineMarkNet checkpoint ({str(exc).splitlines()[0]})") from None
    return model.eval(), ck


def inference_form(model: LineMarkNet) -> LineMarkNet:
    """A copy of ``model`` (eval mode) with its vehicle head fused (:class:`FusedCenterNetHead`): the
    graph that is exported. Same outputs as ``model`` up to float summation order."""
    m = copy.deepcopy(model).eval()
    if m.det_head is not None:
        m.det_head = FusedCenterNetHead(m.det_head)
    return m


def write_graph(wrapper: ExportWrapper, fisheye: torch.Tensor, bev: torch.Tensor, path: str | os.PathLike) -> None:
    """The one ``torch.onnx.export`` call of LineMark (TorchScript exporter, :data:`OPSET`, constant folding: batch
    norms folded into their convs), of ``wrapper`` traced on ``fisheye`` / ``bev``, to ``path`` (no sidecar).
    :mod:`linemark.net.onnx_import` reads files back by exporting a probe through this same call."""
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(wrapper, (fisheye, bev), str(path), opset_version=OPSET, input_names=["fisheye", "bev"],
                          output_names=wrapper.names, dynamo=False, do_constant_folding=True)


def export_onnx(model: LineMarkNet, out_path: str | os.PathLike, training: dict | None = None,
                check: bool = True, seed: int = 0, fuse: bool = True) -> dict:
    """Write ``out_path`` (+ sidecar JSON). Returns ``{"max_abs_diff": ..., "size_bytes": ..., "params": ...}``.

    With ``fuse`` the graph is :func:`inference_form`'s. The parity check runs the unfused torch model and
    onnxruntime on the same random input and compares every output (so it covers the fusion too).
    """
    import onnxruntime as ort

    cfg = model.config
    model = model.eval()
    W, H = cfg.fisheye_size
    bh, bw = cfg.bev_size
    g = torch.Generator().manual_seed(seed)
    fish = torch.randn(4, 3, H, W, generator=g)
    bev = torch.randn(1, 3, bh, bw, generator=g)
    wrapper = ExportWrapper(inference_form(model) if fuse else model).eval()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_suffix(".tmp.onnx")
    write_graph(wrapper, fish, bev, tmp)
    with torch.no_grad():
        ref = ExportWrapper(model).eval()(fish, bev)
    os.replace(tmp, out_path)
    diff = float("nan")
    if check:
        so = ort.SessionOptions()
        so.intra_op_num_threads = 2
        sess = ort.InferenceSession(str(out_path), so, providers=["CPUExecutionProvider"])
        got = sess.run(None, {"fisheye": fish.numpy(), "bev": bev.numpy()})
        diff = max(float(np.abs(a - r.numpy()).max()) for a, r in zip(got, ref, strict=False))
    outputs = {n: list(r.shape) for n, r in zip(wrapper.names, ref, strict=False)}
    prov = {"exporter": f"torch {torch.__version__} torch.onnx (TorchScript), opset {OPSET}",
            "python": platform.python_version(), "params": count_parameters(model), "parity_max_abs_diff": diff}
    write_sidecar(out_path, cfg, {"fisheye": [4, 3, H, W], "bev": [1, 3, bh, bw]}, outputs, training, prov)
    return {"max_abs_diff": diff, "size_bytes": out_path.stat().st_size, "params": count_parameters(model)}


def export_untrained(config_name: str, out_path: str | os.PathLike, seed: int = 0) -> dict:
    """Randomly initialised model of a registry config (for op counting/timing, e.g. ``paper``)."""
    torch.manual_seed(seed)
    return export_onnx(build_model(get_config(config_name)), out_path,
                       training={"note": "untrained (random weights), for op counting and timing only"})

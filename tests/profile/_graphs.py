"""Tiny hand-built LineMarkNet-shaped ONNX graphs (torch-free) for the simulation and CLI tests."""

from __future__ import annotations

import numpy as np
from onnx import TensorProto, helper, numpy_helper


def tiny_net(path=None, fisheye=(4, 3, 32, 48), bev=(1, 3, 24, 20), dynamic=False):
    """fisheye -> /sv_encoder/Conv -> Relu; bev -> /bev_encoder/Conv -> Softmax. Returns the ModelProto."""
    fdims = ["batch", 3, "h", "w"] if dynamic else list(fisheye)
    nodes = [
        helper.make_node("Conv", ["fisheye", "w1"], ["f1"], pads=[1, 1, 1, 1], name="/sv_encoder/conv/Conv"),
        helper.make_node("Relu", ["f1"], ["feat"], name="/sv_encoder/Relu"),
        helper.make_node("Conv", ["bev", "w2"], ["b1"], name="/bev_encoder/Conv"),
        helper.make_node("Softmax", ["b1"], ["seg_probs"], axis=1, name="/seg_head/Softmax"),
    ]
    inits = [numpy_helper.from_array(np.zeros((8, 3, 3, 3), np.float32), "w1"),
             numpy_helper.from_array(np.zeros((4, 3, 1, 1), np.float32), "w2")]
    g = helper.make_graph(nodes, "tiny", [helper.make_tensor_value_info("fisheye", TensorProto.FLOAT, fdims),
                                          helper.make_tensor_value_info("bev", TensorProto.FLOAT, list(bev))],
                          [helper.make_tensor_value_info("feat", TensorProto.FLOAT, None),
                           helper.make_tensor_value_info("seg_probs", TensorProto.FLOAT, None)], initializer=inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    if path is not None:
        import onnx

        onnx.save(m, str(path))
    return m


def tiny_macs(fisheye=(4, 3, 32, 48), bev=(1, 3, 24, 20)) -> int:
    n, _, h, w = fisheye
    _, _, bh, bw = bev
    return n * 8 * h * w * 27 + 4 * bh * bw * 3

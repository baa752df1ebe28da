"""The ONNX op counter on hand-built graphs whose counts are computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
from onnx import TensorProto, helper, numpy_helper

from linemark.errors import ModelError
from linemark.profile.opcount import count_model

F = TensorProto.FLOAT


def _model(nodes, inputs, outputs, inits=(), opset=17):
    g = helper.make_graph(nodes, "g", inputs, outputs, initializer=list(inits))
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)])


def _w(name, *shape):
    return numpy_helper.from_array(np.zeros(shape, np.float32), name)


def _vi(name, shape, t=F):
    return helper.make_tensor_value_info(name, t, shape)


class TestConv:
    def test_single_conv_hand_count(self):
        # 1x3x8x8 -> 3x3 conv, 16 out, pad 1: out 1x16x8x8; MACs = 16*8*8 * 3*3*3 = 27648
        m = _model([helper.make_node("Conv", ["x", "w", "b"], ["y"], pads=[1, 1, 1, 1], name="c")],
                   [_vi("x", [1, 3, 8, 8])], [_vi("y", None)], [_w("w", 16, 3, 3, 3), _w("b", 16)])
        n = count_model(m).nodes[0]
        assert n.macs == 16 * 8 * 8 * 27
        assert n.other_ops == 16 * 8 * 8  # the bias add
        assert n.bytes_read == 4 * (3 * 64 + 16 * 27 + 16)
        assert n.bytes_written == 4 * 16 * 64
        assert n.weight_bytes == 4 * (16 * 27 + 16)
        assert n.issue is None

    def test_grouped_strided_conv(self):
        # depthwise 3x3 stride 2 on 1x32x16x16: out 1x32x8x8, MACs = 32*64*9
        m = _model([helper.make_node("Conv", ["x", "w"], ["y"], group=32, strides=[2, 2], pads=[1, 1, 1, 1])],
                   [_vi("x", [1, 32, 16, 16])], [_vi("y", None)], [_w("w", 32, 1, 3, 3)])
        assert count_model(m).nodes[0].macs == 32 * 64 * 9

    def test_conv_transpose(self):
        # 1x8x4x4 -> ConvTranspose k2 s2 to 4 channels: MACs = in elems * Cout * k*k = 128 * 4 * 4
        m = _model([helper.make_node("ConvTranspose", ["x", "w"], ["y"], strides=[2, 2])],
                   [_vi("x", [1, 8, 4, 4])], [_vi("y", None)], [_w("w", 8, 4, 2, 2)])
        n = count_model(m).nodes[0]
        assert n.macs == 128 * 16
        assert n.bytes_written == 4 * 4 * 8 * 8


class TestMatMul:
    def test_batched_matmul(self):
        m = _model([helper.make_node("MatMul", ["a", "b"], ["y"])],
                   [_vi("a", [2, 5, 7]), _vi("b", [2, 7, 3])], [_vi("y", None)])
        n = count_model(m).nodes[0]
        assert n.macs == 2 * 5 * 3 * 7
        assert n.bytes_read == 4 * (70 + 42) and n.bytes_written == 4 * 30

    def test_broadcast_matmul_with_weight(self):
        m = _model([helper.make_node("MatMul", ["a", "w"], ["y"])],
                   [_vi("a", [4, 10, 6])], [_vi("y", None)], [_w("w", 6, 9)])
        assert count_model(m).nodes[0].macs == 4 * 10 * 9 * 6

    def test_gemm_trans_b_bias(self):
        m = _model([helper.make_node("Gemm", ["a", "w", "c"], ["y"], transB=1)],
                   [_vi("a", [3, 20])], [_vi("y", None)], [_w("w", 11, 20), _w("c", 11)])
        n = count_model(m).nodes[0]
        assert n.macs == 3 * 11 * 20 and n.other_ops == 33

    def test_einsum(self):
        m = _model([helper.make_node("Einsum", ["a", "b"], ["y"], equation="bij,bjk->bik")],
                   [_vi("a", [2, 3, 4]), _vi("b", [2, 4, 5])], [_vi("y", None)])
        assert count_model(m).nodes[0].macs == 2 * 3 * 4 * 5


def _small_block():
    """Conv -> BN -> ReLU -> (+ skip) -> Softmax over channels -> Resize x2, plus a Reshape (a view)."""
    nodes = [
        helper.make_node("Conv", ["x", "w"], ["c"], pads=[1, 1, 1, 1], name="/blk/conv/Conv"),
        helper.make_node("BatchNormalization", ["c", "s", "o", "mu", "var"], ["bn"], name="/blk/bn/BN"),
        helper.make_node("Relu", ["bn"], ["r"], name="/blk/Relu"),
        helper.make_node("Add", ["r", "x"], ["a"], name="/blk/Add"),
        helper.make_node("Softmax", ["a"], ["sm"], axis=1, name="/head/Softmax"),
        helper.make_node("Resize", ["sm", "", "scales"], ["up"], mode="linear", name="/head/Resize"),
        helper.make_node("Reshape", ["up", "shape"], ["y"], name="/head/Reshape"),
    ]
    inits = [_w("w", 4, 4, 3, 3), _w("s", 4), _w("o", 4), _w("mu", 4), _w("var", 4),
             numpy_helper.from_array(np.array([1, 1, 2, 2], np.float32), "scales"),
             numpy_helper.from_array(np.array([1, 4, -1], np.int64), "shape")]
    return _model(nodes, [_vi("x", [1, 4, 6, 6])], [_vi("y", None)], inits)


class TestSmallBlock:
    def test_per_node_and_totals(self):
        gc = count_model(_small_block())
        by = {n.op_type: n for n in gc.nodes}
        e = 4 * 6 * 6  # elements of the block's activations
        assert by["Conv"].macs == e * 4 * 9
        assert by["BatchNormalization"].other_ops == 2 * e
        assert by["Relu"].other_ops == e and by["Add"].other_ops == e
        assert by["Softmax"].other_ops == 5 * e
        assert by["Resize"].other_ops == 8 * 4 * 12 * 12
        assert by["Resize"].bytes_written == 4 * 4 * 144
        assert by["Reshape"].kernel is False and by["Reshape"].bytes_total == 0
        assert gc.total_macs == e * 36
        assert gc.issues == []

    def test_grouping_by_block_and_op(self):
        gc = count_model(_small_block())
        blocks = gc.group("block")
        assert set(blocks) == {"blk", "head"}
        assert blocks["blk"]["macs"] == gc.total_macs and blocks["head"]["macs"] == 0
        assert gc.group("op_type")["Relu"]["nodes"] == 1


class TestBadInput:
    def test_not_onnx(self, tmp_path):
        p = tmp_path / "model.onnx"
        p.write_text("this is not a protobuf\n")
        with pytest.raises(ModelError, match=r"model\.onnx.*not an ONNX model"):
            count_model(p)

    def test_missing_file(self, tmp_path):
        with pytest.raises(ModelError, match="not found"):
            count_model(tmp_path / "nope.onnx")

    def test_dynamic_shape_names_node_and_counts_rest(self):
        nodes = [helper.make_node("Relu", ["x"], ["r"], name="relu0"),
                 helper.make_node("Conv", ["r", "w"], ["y"], name="dyn_conv")]
        m = _model(nodes, [_vi("x", ["batch", 3, "h", "w"])], [_vi("y", None)], [_w("w", 8, 3, 1, 1)])
        gc = count_model(m)
        issues = "\n".join(gc.issues)
        assert "graph input 'x' has dynamic shape" in issues
        assert "node 'dyn_conv' (Conv)" in issues and "unknown or dynamic shape" in issues
        # fixing the input shape makes everything countable
        gc2 = count_model(m, input_shapes={"x": (2, 3, 5, 5)})
        assert gc2.issues == [] and gc2.nodes[1].macs == 2 * 8 * 25 * 3

    def test_unknown_op_reported_rest_counted(self):
        nodes = [helper.make_node("MatMul", ["a", "b"], ["m"], name="mm"),
                 helper.make_node("FancyOp", ["m"], ["y"], name="fancy", domain="com.example")]
        g = helper.make_graph(nodes, "g", [_vi("a", [2, 3]), _vi("b", [3, 4])], [_vi("y", [2, 4])],
                              value_info=[_vi("m", [2, 4])])
        m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17), helper.make_opsetid("com.example", 1)])
        gc = count_model(m)
        assert gc.total_macs == 24
        assert any("fancy" in s and "no counting rule" in s for s in gc.issues)

    def test_bad_input_shape_name(self):
        with pytest.raises(ModelError, match="not a graph input"):
            count_model(_small_block(), input_shapes={"nope": (1,)})


def test_export_wrapper_scope_is_dropped():
    nodes = [helper.make_node("Relu", ["x"], ["a"], name="/model/enc/Relu"),
             helper.make_node("Relu", ["a"], ["b"], name="/model/head/Relu"),
             helper.make_node("Sigmoid", ["b"], ["y"], name="Sigmoid_0")]
    gc = count_model(_model(nodes, [_vi("x", [1, 4])], [_vi("y", None)]))
    assert set(gc.group("block")) == {"enc", "head", "(root)"}


def test_exporter_shape_math_is_folded():
    """Pad whose pads come from Shape -> Slice -> Concat (as the TorchScript exporter emits) is resolved."""
    nodes = [helper.make_node("Shape", ["x"], ["s"]),
             helper.make_node("Slice", ["s", "st", "en"], ["hw"]),  # [H, W]
             helper.make_node("Sub", ["hw", "hw"], ["z"]),  # [0, 0]
             helper.make_node("Concat", ["zeros2", "z", "zeros2", "one_one"], ["pads"], axis=0),
             helper.make_node("Pad", ["x", "pads"], ["p"], name="pad"),
             helper.make_node("Conv", ["p", "w"], ["y"], name="conv")]
    ints = lambda name, v: numpy_helper.from_array(np.array(v, np.int64), name)  # noqa: E731
    inits = [ints("st", [2]), ints("en", [4]), ints("zeros2", [0, 0]), ints("one_one", [1, 1]), _w("w", 2, 3, 1, 1)]
    gc = count_model(_model(nodes, [_vi("x", [1, 3, 4, 5])], [_vi("y", None)], inits))
    assert gc.issues == []
    conv = next(n for n in gc.nodes if n.name == "conv")
    assert conv.macs == 2 * 5 * 6 * 3  # padded to 5x6


def test_dynamo_namespace_metadata_gives_scope():
    node = helper.make_node("Relu", ["x"], ["y"], name="node_relu")
    entry = node.metadata_props.add()
    entry.key = "namespace"
    entry.value = ": pkg.Net/sv_encoder: pkg.DLA/sv_encoder.level2: pkg.Tree/relu: aten.relu.default"
    other = helper.make_node("Relu", ["y"], ["z"], name="/bev_encoder/Relu")
    gc = count_model(_model([node, other], [_vi("x", [1, 4])], [_vi("z", None)]))
    assert gc.nodes[0].scope == ("sv_encoder", "level2")
    assert gc.nodes[0].block(2) == "sv_encoder/level2" and gc.nodes[1].block() == "bev_encoder"


def test_quantised_conv_counts_macs_and_int8_bytes():
    u8 = TensorProto.UINT8
    sc = lambda n: numpy_helper.from_array(np.array(0.1, np.float32), n)  # noqa: E731
    zp = lambda n, dt: numpy_helper.from_array(np.array(0, dt), n)  # noqa: E731
    inits = [sc("xs"), zp("xz", np.uint8), numpy_helper.from_array(np.zeros((4, 2, 3, 3), np.int8), "w"),
             sc("ws"), zp("wz", np.int8), sc("ys"), zp("yz", np.uint8)]
    node = helper.make_node("QLinearConv", ["x", "xs", "xz", "w", "ws", "wz", "ys", "yz"], ["y"], pads=[1, 1, 1, 1])
    gc = count_model(_model([node], [_vi("x", [1, 2, 5, 5], u8)], [_vi("y", None, u8)], inits))
    n = gc.nodes[0]
    assert n.macs == 4 * 25 * 2 * 9 and n.other_ops == 0
    assert n.bytes_written == 4 * 25 and n.itemsize == 1

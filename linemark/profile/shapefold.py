"""Resolve exporter-emitted shape arithmetic so ONNX shape inference sees static shapes.

The TorchScript exporter computes pads/reshape targets at run time (``Shape -> Gather -> Sub -> Concat ->
Pad``). ONNX shape inference cannot always see through that, so we evaluate such small integer
subgraphs (inputs constant, or the ``Shape`` of a known-shape tensor) with ``onnx.reference`` and
substitute the results as initializers, then infer again. Only tensors of at most ``_SMALL`` elements
are ever evaluated, so this costs milliseconds even on the 555-GMAC ``paper`` graph.
"""

from __future__ import annotations

import math

import numpy as np
import onnx
from onnx import helper, numpy_helper, shape_inference
from onnx.reference import ReferenceEvaluator

_FOLDABLE = frozenset({"Shape", "Gather", "Unsqueeze", "Squeeze", "Concat", "Slice", "Add", "Sub", "Mul",
                       "Div", "Mod", "Cast", "Equal", "Where", "Neg", "Floor", "Ceil", "Min", "Max",
                       "ReduceProd", "Reshape", "Constant", "Identity", "Range", "Less", "Greater", "Not",
                       "Transpose", "ConstantOfShape"})
_MAX_FOLD_ROUNDS = 8
_SMALL = 64


def _attr(node: onnx.NodeProto, name: str, default=None):
    for a in node.attribute:
        if a.name == name:
            return helper.get_attribute_value(a)
    return default


def _known_dims(g: onnx.GraphProto) -> dict[str, tuple[int, ...]]:
    """Fully known shapes of the graph's tensors (value_info, inputs, outputs, initializers)."""
    out: dict[str, tuple[int, ...]] = {}
    for vi in list(g.input) + list(g.value_info) + list(g.output):
        tt = vi.type.tensor_type
        if tt.HasField("shape") and all(d.HasField("dim_value") for d in tt.shape.dim):
            out[vi.name] = tuple(d.dim_value for d in tt.shape.dim)
    out.update({i.name: tuple(i.dims) for i in g.initializer})
    return out


def _infer(m: onnx.ModelProto) -> onnx.ModelProto:
    return shape_inference.infer_shapes(m, check_type=False, strict_mode=False, data_prop=True)


def _fold_shape_math(m: onnx.ModelProto) -> bool:
    """Replace foldable small integer subgraphs by initializers; True if anything was folded."""
    g = m.graph
    dims_of = _known_dims(g)
    small_const = {i.name for i in g.initializer if math.prod(i.dims) <= _SMALL}
    known: set[str] = set(small_const)
    const_vals = {i.name: numpy_helper.to_array(i) for i in g.initializer if i.name in small_const}
    chosen: list[onnx.NodeProto] = []
    shape_values: dict[str, np.ndarray] = {}
    for node in g.node:
        if node.domain not in ("", "ai.onnx") or node.op_type not in _FOLDABLE:
            continue
        if node.op_type == "Shape":
            if node.input[0] not in dims_of:
                continue
            dims = np.array(dims_of[node.input[0]], dtype=np.int64)
            start, end = _attr(node, "start", 0), _attr(node, "end", None)
            shape_values[node.output[0]] = dims[start:end]
            known.add(node.output[0])
            chosen.append(node)
            continue
        if node.op_type == "Constant":
            v = _attr(node, "value")
            if v is None or math.prod(v.dims) > _SMALL:
                continue
            const_vals[node.output[0]] = numpy_helper.to_array(v)
        elif node.op_type in ("ConstantOfShape", "Range"):  # could be large: size known before evaluating
            args = [const_vals.get(i) for i in node.input]
            if any(a is None for a in args):
                continue
            size = (math.prod(int(d) for d in args[0].reshape(-1)) if node.op_type == "ConstantOfShape"
                    else math.ceil((float(args[1]) - float(args[0])) / float(args[2] or 1)))
            if size > _SMALL:
                continue
        elif not all((not i) or i in known for i in node.input):
            continue
        chosen.append(node)
        known.update(o for o in node.output if o)
    evaluated = [n for n in chosen if n.op_type != "Shape"]
    if not chosen or (not shape_values and all(n.op_type == "Constant" for n in evaluated)):
        return False
    values: dict[str, np.ndarray] = dict(shape_values)
    if evaluated:
        feeds = {**shape_values, **{k: v for k, v in const_vals.items() if k in small_const}}
        needed = {i for n in evaluated for i in n.input if i}
        inputs = [helper.make_tensor_value_info(k, helper.np_dtype_to_tensor_dtype(v.dtype), v.shape)
                  for k, v in feeds.items() if k in needed]
        outs = [o for n in evaluated for o in n.output if o]
        sub = helper.make_model(
            helper.make_graph(list(evaluated), "fold", inputs,
                              [helper.make_tensor_value_info(o, onnx.TensorProto.UNDEFINED, None) for o in outs]),
            opset_imports=list(m.opset_import))
        try:
            res = ReferenceEvaluator(sub).run(None, {k: v for k, v in feeds.items() if k in needed})
        except Exception:
            return False
        values.update({o: np.asarray(r) for o, r in zip(outs, res, strict=True)})
    values = {k: v for k, v in values.items() if v.size <= _SMALL}
    folded = {id(n) for n in chosen if all((not o) or o in values for o in n.output)}
    if not folded:
        return False
    keep = [n for n in g.node if id(n) not in folded]
    graph_outputs = {o.name for o in g.output}
    new_inits = [numpy_helper.from_array(v, k) for k, v in values.items() if k not in graph_outputs]
    del g.node[:]
    g.node.extend(keep)
    g.initializer.extend(new_inits)
    return True


def infer_with_folding(m: onnx.ModelProto) -> onnx.ModelProto:
    """Shape inference, then up to ``_MAX_FOLD_ROUNDS`` rounds of folding + inference."""
    m = _infer(m)
    for _ in range(_MAX_FOLD_ROUNDS):
        if not _fold_shape_math(m):
            break
        m = _infer(m)
    return m

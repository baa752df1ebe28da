"""Per-node operation and memory-traffic count of an ONNX graph, from its inferred shapes.

For every node of an exported graph this gives

* ``macs``: multiply-accumulates of the dense ops (Conv, ConvTranspose, MatMul, Gemm, Einsum and their
  quantised forms). The convention is the one of ``torch.utils.flop_counter.FlopCounterMode``:
  ``FLOPs = 2 x MACs`` and bias additions are not part of the MACs (they land in ``other_ops``);
* ``other_ops``: elementwise / reduction / normalisation / resampling arithmetic (per output or input
  element, see ``_PER_OUT`` below), the part FlopCounterMode does not count;
* ``bytes_read`` / ``bytes_written``: every input tensor (activations and weights) read once and every
  output written once, at the tensor's own element size: the minimum traffic of a kernel that does not
  fuse with its neighbours (what a roofline needs).

Only ``onnx`` is needed (no torch, no onnxruntime). A node that cannot be counted (an op without a rule,
a dynamic or unknown shape) is reported with an ``issue`` naming it; the rest of the graph is still counted.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import onnx
from onnx import helper

from linemark.errors import ModelError
from linemark.profile.shapefold import infer_with_folding

# Ops that the runtime implements as metadata changes (no kernel, no traffic).
VIEW_OPS = frozenset({
    "Reshape", "Squeeze", "Unsqueeze", "Flatten", "Identity", "Shape", "Size", "Constant", "Dropout",
})
# Ops that move data without arithmetic: traffic only.
MOVE_OPS = frozenset({
    "Transpose", "Concat", "Slice", "Gather", "GatherElements", "GatherND", "Split", "Pad", "Expand",
    "Tile", "Cast", "CastLike", "DepthToSpace", "SpaceToDepth", "ScatterND", "ScatterElements", "Range",
    "ConstantOfShape", "NonZero", "Trilu", "EyeLike", "OneHot",
})
# Arithmetic per output element (rough instruction counts; these ops are memory bound on every target).
_PER_OUT: dict[str, int] = {
    **{op: 1 for op in ("Add", "Sub", "Mul", "Div", "Relu", "Max", "Min", "Neg", "Abs", "Sqrt", "Reciprocal",
                        "Pow", "Exp", "Log", "Erf", "Where", "Equal", "Less", "Greater", "LessOrEqual",
                        "GreaterOrEqual", "Not", "And", "Or", "Xor", "Floor", "Ceil", "Round", "Sign", "Mod",
                        "Sum", "Mean", "IsNaN", "IsInf", "BitShift")},
    "LeakyRelu": 2, "PRelu": 2, "Clip": 2, "Elu": 3, "Selu": 3, "Celu": 3, "Softplus": 2, "Softsign": 2,
    "Sigmoid": 4, "Tanh": 4, "HardSigmoid": 3, "HardSwish": 4, "Gelu": 8, "Mish": 8, "ThresholdedRelu": 1,
    "Softmax": 5, "LogSoftmax": 6, "Hardmax": 2,
    "BatchNormalization": 2, "LayerNormalization": 8, "InstanceNormalization": 8, "GroupNormalization": 8,
    "LpNormalization": 4, "RMSNormalization": 6, "SimplifiedLayerNormalization": 6,
    "QuantizeLinear": 2, "DequantizeLinear": 2, "DynamicQuantizeLinear": 4,
}
# Arithmetic per *input* element (reductions).
_PER_IN: dict[str, int] = {
    **{op: 1 for op in ("ReduceMean", "ReduceSum", "ReduceMax", "ReduceMin", "ReduceProd", "ReduceL1",
                        "ArgMax", "ArgMin", "GlobalAveragePool", "GlobalMaxPool", "CumSum", "TopK")},
    "ReduceL2": 2, "ReduceSumSquare": 2, "ReduceLogSumExp": 3, "GlobalLpPool": 2,
}
_RESIZE_PER_OUT = {"nearest": 0, "linear": 8, "cubic": 32}
_SHAPE_DTYPES = frozenset({onnx.TensorProto.INT64, onnx.TensorProto.INT32, onnx.TensorProto.BOOL})


class _Uncountable(Exception):
    """A node's count needs a shape or attribute that is not known."""


@dataclass(frozen=True)
class TensorInfo:
    """Shape and element size of one tensor; unknown dims are the symbolic name (str) or None."""

    name: str
    dims: tuple[int | str | None, ...] | None
    elem_type: int

    @property
    def known(self) -> bool:
        return self.dims is not None and all(isinstance(d, int) and d >= 0 for d in self.dims)

    @property
    def itemsize(self) -> int:
        try:
            return helper.tensor_dtype_to_np_dtype(self.elem_type).itemsize
        except Exception:  # undefined / string element types
            return 4

    @property
    def numel(self) -> int:
        """Element count; raises :class:`_Uncountable` if any dim is unknown."""
        if not self.known:
            raise _Uncountable(f"tensor '{self.name}' has unknown or dynamic shape {self.describe()}")
        return math.prod(self.dims)  # type: ignore[arg-type]

    @property
    def nbytes(self) -> int:
        return self.numel * self.itemsize

    def describe(self) -> str:
        if self.dims is None:
            return "(no shape)"
        return "[" + ", ".join("?" if d is None else str(d) for d in self.dims) + "]"


@dataclass(frozen=True)
class NodeCount:
    """Count of one ONNX node. ``scope`` is its module path (e.g. ``("sv_encoder", "level2")``)."""

    name: str
    op_type: str
    scope: tuple[str, ...]
    macs: int
    other_ops: int
    bytes_read: int
    bytes_written: int
    weight_bytes: int
    kernel: bool  # False for views and tiny shape arithmetic: no launch on a real runtime
    itemsize: int  # element size of the first output (bytes)
    issue: str | None = None

    @property
    def bytes_total(self) -> int:
        return self.bytes_read + self.bytes_written

    @property
    def flops(self) -> int:
        """FLOP-equivalent arithmetic: 2 per MAC plus the other ops."""
        return 2 * self.macs + self.other_ops

    def block(self, depth: int = 1) -> str:
        """The first ``depth`` levels of the module path (``"(root)"`` for graph-level nodes)."""
        return "/".join(self.scope[:depth]) if self.scope else "(root)"


@dataclass(frozen=True)
class GraphCount:
    """All node counts of one graph plus graph-level notes. Totals are sums over the counted nodes."""

    source: str
    nodes: tuple[NodeCount, ...]
    inputs: dict[str, tuple[int | str | None, ...] | None]
    graph_issues: tuple[str, ...] = field(default=())

    @property
    def total_macs(self) -> int:
        return sum(n.macs for n in self.nodes)

    @property
    def total_other_ops(self) -> int:
        return sum(n.other_ops for n in self.nodes)

    @property
    def total_bytes(self) -> int:
        return sum(n.bytes_total for n in self.nodes)

    @property
    def total_weight_bytes(self) -> int:
        return sum(n.weight_bytes for n in self.nodes)

    @property
    def issues(self) -> list[str]:
        """Graph-level notes then one line per node that could not be (fully) counted."""
        return list(self.graph_issues) + [f"node '{n.name}' ({n.op_type}): {n.issue}"
                                          for n in self.nodes if n.issue]

    def group(self, key: str = "block", depth: int = 1) -> dict[str, dict[str, int]]:
        """Sums of macs / other_ops / bytes / nodes per ``block`` (module path prefix) or ``op_type``."""
        out: dict[str, dict[str, int]] = {}
        for n in self.nodes:
            k = n.block(depth) if key == "block" else n.op_type
            g = out.setdefault(k, {"macs": 0, "other_ops": 0, "bytes": 0, "nodes": 0})
            g["macs"] += n.macs
            g["other_ops"] += n.other_ops
            g["bytes"] += n.bytes_total
            g["nodes"] += 1
        return out


# --------------------------------------------------------------------------------------------- loading
def load_model(path: str | os.PathLike) -> onnx.ModelProto:
    """Read an ONNX file without its external weights (only shapes are needed). Raises :class:`ModelError`."""
    p = Path(path)
    if not p.is_file():
        raise ModelError(f"{p}: model file not found")
    try:
        model = onnx.load(str(p), load_external_data=False)
    except Exception as exc:  # protobuf DecodeError and friends
        raise ModelError(f"{p}: not an ONNX model (cannot parse ModelProto: {exc})") from None
    if model.ir_version <= 0 or not model.graph.node:
        raise ModelError(f"{p}: not an ONNX model (graph: no nodes or no ir_version)")
    return model


def _override_inputs(model: onnx.ModelProto, input_shapes: Mapping[str, Sequence[int]], src: str) -> None:
    by_name = {i.name: i for i in model.graph.input}
    for name, dims in input_shapes.items():
        if name not in by_name:
            raise ModelError(f"{src}: input_shapes names '{name}', not a graph input "
                             f"(inputs: {sorted(by_name)})")
        t = by_name[name].type.tensor_type
        t.shape.ClearField("dim")
        for d in dims:
            t.shape.dim.add().dim_value = int(d)
    del model.graph.value_info[:]  # stale shapes downstream of the new inputs
    for o in model.graph.output:
        if o.type.tensor_type.HasField("shape"):
            o.type.tensor_type.ClearField("shape")


def _tensor_table(graph: onnx.GraphProto) -> tuple[dict[str, TensorInfo], set[str]]:
    table: dict[str, TensorInfo] = {}

    def from_value_info(vi: onnx.ValueInfoProto) -> None:
        tt = vi.type.tensor_type
        dims = None
        if tt.HasField("shape"):
            dims = tuple(d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in tt.shape.dim)
        table[vi.name] = TensorInfo(vi.name, dims, tt.elem_type)

    for vi in list(graph.input) + list(graph.value_info) + list(graph.output):
        from_value_info(vi)
    weights = set()
    for init in graph.initializer:
        table[init.name] = TensorInfo(init.name, tuple(init.dims), init.data_type)
        weights.add(init.name)
    for node in graph.node:  # Constant outputs are weights too
        if node.op_type == "Constant":
            weights.update(node.output)
    return table, weights


# --------------------------------------------------------------------------------------------- rules
def _attr(node: onnx.NodeProto, name: str, default=None):
    for a in node.attribute:
        if a.name == name:
            return helper.get_attribute_value(a)
    return default


def _need(t: TensorInfo | None, what: str) -> TensorInfo:
    if t is None:
        raise _Uncountable(f"{what} is missing")
    if not t.known:
        raise _Uncountable(f"{what} '{t.name}' has unknown or dynamic shape {t.describe()}")
    return t


def _count_dense(node: onnx.NodeProto, ins: list, outs: list) -> tuple[int, int]:
    """(macs, other_ops) of the dense ops."""
    op = node.op_type
    y = _need(outs[0] if outs else None, "output")
    if op in ("Conv", "ConvInteger", "QLinearConv"):
        w = _need(ins[3] if op == "QLinearConv" else ins[1], "weight")
        macs = y.numel * math.prod(w.dims[1:])  # per output element: Cin/group x kernel
        bias_idx = {"Conv": 2, "QLinearConv": 8}.get(op)  # ConvInteger has zero points there, no bias
        bias = y.numel if bias_idx is not None and len(ins) > bias_idx and ins[bias_idx] is not None else 0
        return macs, bias
    if op == "ConvTranspose":
        x, w = _need(ins[0], "input"), _need(ins[1], "weight")
        macs = x.numel * math.prod(w.dims[1:])  # per input element: Cout/group x kernel
        return macs, (y.numel if len(ins) > 2 and ins[2] is not None else 0)
    if op in ("MatMul", "MatMulInteger", "QLinearMatMul"):
        a = _need(ins[0], "input A")
        k = a.dims[-1]
        return y.numel * k, 0
    if op == "Gemm":
        a = _need(ins[0], "input A")
        k = a.dims[0] if _attr(node, "transA", 0) else a.dims[1]
        bias = y.numel if len(ins) > 2 and ins[2] is not None else 0
        return y.numel * k, bias
    if op == "Einsum":
        eq = _attr(node, "equation", b"")
        eq = eq.decode() if isinstance(eq, bytes) else eq
        lhs = eq.replace(" ", "").split("->")[0].split(",")
        sizes: dict[str, int] = {}
        for term, t in zip(lhs, ins, strict=False):
            t = _need(t, "einsum operand")
            if "..." in term:
                raise _Uncountable("einsum with ellipsis has no counting rule")
            sizes.update(zip(term, t.dims, strict=False))
        return math.prod(sizes.values()), 0
    raise AssertionError(op)


_DENSE = frozenset({"Conv", "ConvInteger", "QLinearConv", "ConvTranspose", "MatMul", "MatMulInteger",
                    "QLinearMatMul", "Gemm", "Einsum"})


def _count_other(node: onnx.NodeProto, ins: list, outs: list) -> int:
    op = node.op_type
    if op in _PER_OUT:
        return _PER_OUT[op] * _need(outs[0] if outs else None, "output").numel
    if op in _PER_IN:
        return _PER_IN[op] * _need(ins[0] if ins else None, "input").numel
    if op in ("MaxPool", "AveragePool", "LpPool"):
        k = _attr(node, "kernel_shape")
        return _need(outs[0], "output").numel * math.prod(k)
    if op == "Resize" or op == "Upsample":
        mode = _attr(node, "mode", b"nearest")
        mode = mode.decode() if isinstance(mode, bytes) else mode
        return _RESIZE_PER_OUT.get(mode, 8) * _need(outs[0], "output").numel
    if op in MOVE_OPS or op in VIEW_OPS:
        return 0
    raise _Uncountable(f"op type '{op}' has no counting rule (bytes counted, 0 ops)")


def _scope(node: onnx.NodeProto) -> tuple[str, ...]:
    """Module path of a node: from the dynamo exporter's ``namespace`` metadata, else from the
    TorchScript exporter's node name ``/a/b/Conv``."""
    for p in node.metadata_props:
        if p.key == "namespace":
            # ": pkg.Root/sv_encoder: pkg.DLA/sv_encoder.level2: pkg.Tree/conv2d: aten.conv2d.default"
            parts = [s.split(":")[0].strip() for s in p.value.split("/")][1:-1]
            out, parent = [], ""
            for full in (s for s in parts if s):  # "sv_encoder.level2" under "sv_encoder" -> "level2"
                out.append(full[len(parent) + 1:] if parent and full.startswith(parent + ".") else full)
                parent = full
            return tuple(out)
    if node.name.startswith("/"):
        return tuple(s for s in node.name.split("/")[1:-1] if s)
    return ()


def count_node(node: onnx.NodeProto, table: Mapping[str, TensorInfo], weights: set[str]) -> NodeCount:
    """Count one node given the tensor table of its graph (never raises for a bad shape: sets ``issue``)."""
    ins = [table.get(n) if n else None for n in node.input]
    outs = [table.get(n) if n else None for n in node.output]
    issue = None
    macs = other = 0
    try:
        if node.op_type in ("If", "Loop", "Scan"):
            raise _Uncountable("control-flow node: its subgraph is not counted")
        if node.op_type in _DENSE:
            macs, other = _count_dense(node, ins, outs)
        else:
            other = _count_other(node, ins, outs)
    except _Uncountable as exc:
        issue = str(exc)
    except (TypeError, IndexError, ValueError) as exc:  # malformed attributes / arity
        issue = f"cannot read attributes or operands ({exc})"

    def nbytes(ts: list) -> int:
        return sum(t.nbytes for t in ts if t is not None and t.known)

    unknown_out = [n for n, t in zip(node.output, outs, strict=False) if n and (t is None or not t.known)]
    if unknown_out and issue is None:
        issue = f"output '{unknown_out[0]}' has unknown or dynamic shape (bytes undercounted)"
    shape_math = bool(outs) and all(
        t is not None and t.known and t.elem_type in _SHAPE_DTYPES and t.numel <= 64 for t in outs)
    kernel = node.op_type not in VIEW_OPS and not shape_math
    read = nbytes(ins) if kernel else 0
    written = nbytes(outs) if kernel else 0
    wbytes = nbytes([t for n, t in zip(node.input, ins, strict=False) if n in weights]) if kernel else 0
    first = next((t for t in outs if t is not None), None)
    return NodeCount(name=node.name or f"{node.op_type}_{node.output[0] if node.output else ''}",
                     op_type=node.op_type, scope=_scope(node), macs=int(macs), other_ops=int(other),
                     bytes_read=int(read), bytes_written=int(written), weight_bytes=int(wbytes),
                     kernel=kernel, itemsize=first.itemsize if first else 4, issue=issue)


def _strip_common_scope(nodes: tuple[NodeCount, ...]) -> tuple[NodeCount, ...]:
    """Drop a module-path level that every scoped node shares (an export wrapper such as ``model``)."""
    from dataclasses import replace

    while True:
        heads = {n.scope[0] for n in nodes if n.scope}
        if len(heads) != 1 or not any(len(n.scope) > 1 for n in nodes):
            return nodes
        nodes = tuple(replace(n, scope=n.scope[1:]) if n.scope else n for n in nodes)


def count_model(model: onnx.ModelProto | str | os.PathLike,
                input_shapes: Mapping[str, Sequence[int]] | None = None) -> GraphCount:
    """Count every node of a model (a path or a loaded ``ModelProto``).

    ``input_shapes`` fixes dynamic graph inputs, e.g. ``{"fisheye": (4, 3, 960, 1280)}``, and re-runs
    shape inference (with data propagation, so exporter-emitted ``Shape -> Reshape`` chains resolve).
    Raises :class:`ModelError` only for a file that is not ONNX; uncountable nodes carry an ``issue``.
    """
    if isinstance(model, onnx.ModelProto):
        src = model.graph.name or "<model>"
        m = onnx.ModelProto()
        m.CopyFrom(model)
    else:
        src = str(model)
        m = load_model(model)
    if input_shapes:
        _override_inputs(m, input_shapes, src)
    graph_issues: list[str] = []
    try:
        m = infer_with_folding(m)
    except Exception as exc:  # inconsistent graph: count with whatever shapes the file carries
        graph_issues.append(f"{src}: shape inference failed ({str(exc).splitlines()[0][:200]}); "
                            "counting with the shapes stored in the file")
    table, weights = _tensor_table(m.graph)
    init_names = {i.name for i in m.graph.initializer}
    inputs = {i.name: table[i.name].dims for i in m.graph.input if i.name not in init_names}
    for name in inputs:
        if not table[name].known:
            graph_issues.append(f"{src}: graph input '{name}' has dynamic shape {table[name].describe()}; "
                                "pass input_shapes (CLI: --input-shape NAME=DxDxD) to fix it")
    nodes = _strip_common_scope(tuple(count_node(n, table, weights) for n in m.graph.node))
    return GraphCount(source=src, nodes=nodes, inputs=inputs, graph_issues=tuple(graph_issues))

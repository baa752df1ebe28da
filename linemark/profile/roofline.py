"""Per-node roofline time of a counted ONNX graph on one compute unit of a platform (SIMULATED).

For node i on unit u (constants from :mod:`linemark.profile.platforms`)::

    compute_s = 2 * macs / (peak_ops * dense_eff) + other_ops / (peak_ops * vector_eff)
    memory_s  = bytes * (unit_elem_bytes / tensor_elem_bytes) / (dram_bw * dram_eff)
    time_s    = max(compute_s, memory_s) + launch_s          (views and shape arithmetic: 0)

and the graph's time is the sum over nodes plus a fixed per-inference overhead. The graph is counted at
its exported precision (fp32); fp16 / int8 units move 1/2 / 1/4 of those bytes. No fusion and no cache
reuse between nodes are modelled: a lower bound on traffic for unfused kernels, i.e. what a
straightforward GPU/DSP runtime does. This is a model, not a measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

from linemark.errors import ConfigError
from linemark.profile.opcount import GraphCount, NodeCount
from linemark.profile.platforms import Platform


@dataclass(frozen=True)
class ComputeUnit:
    """One place the network can run. ``peak_ops`` counts a MAC as 2 ops; ``bandwidth_Bps`` is sustained."""

    key: str
    label: str
    peak_ops: float
    dense_eff: float
    vector_eff: float
    bandwidth_Bps: float
    elem_bytes: int
    launch_s: float
    inference_overhead_s: float


UNIT_KEYS = ("gpu-fp32", "gpu-fp16", "dsp-int8")


def compute_units(p: Platform) -> dict[str, ComputeUnit]:
    """The three units of issue 6 built from the platform's constants."""
    bw = p["dram_bw_Bps"] * p["dram_efficiency"]
    fp32 = p["gpu_fp32_peak_flops"]
    hvx = p["hvx_units"] * p["hvx_int8_macs_per_cycle"] * 2 * p["hvx_clock_hz"]
    gpu = dict(dense_eff=p["gpu_dense_efficiency"], vector_eff=p["gpu_vector_efficiency"], bandwidth_Bps=bw,
               launch_s=p["gpu_launch_s"], inference_overhead_s=p["gpu_inference_overhead_s"])
    return {
        "gpu-fp32": ComputeUnit("gpu-fp32", "Adreno 530 GPU, fp32", fp32, elem_bytes=4, **gpu),
        "gpu-fp16": ComputeUnit("gpu-fp16", "Adreno 530 GPU, fp16", fp32 * p["gpu_fp16_rate"], elem_bytes=2, **gpu),
        "dsp-int8": ComputeUnit("dsp-int8", "Hexagon 680 HVX, int8", hvx, p["hvx_dense_efficiency"],
                                p["hvx_vector_efficiency"], bw, 1, p["hvx_launch_s"], p["hvx_inference_overhead_s"]),
    }


def get_unit(p: Platform, key: str) -> ComputeUnit:
    units = compute_units(p)
    if key not in units:
        raise ConfigError(f"--unit {key!r}: choose one of {', '.join(units)}")
    return units[key]


@dataclass(frozen=True)
class NodeTime:
    """Simulated time of one node (seconds)."""

    name: str
    op_type: str
    block: str
    compute_s: float
    memory_s: float
    launch_s: float

    @property
    def total_s(self) -> float:
        return max(self.compute_s, self.memory_s) + self.launch_s

    @property
    def bound(self) -> str:
        if self.compute_s == 0 and self.memory_s == 0:
            return "none"
        return "compute" if self.compute_s >= self.memory_s else "memory"


def node_time(n: NodeCount, unit: ComputeUnit, block_depth: int = 1) -> NodeTime:
    """Roofline time of one counted node on ``unit`` (see the module docstring)."""
    if not n.kernel:
        return NodeTime(n.name, n.op_type, n.block(block_depth), 0.0, 0.0, 0.0)
    compute = 2 * n.macs / (unit.peak_ops * unit.dense_eff) + n.other_ops / (unit.peak_ops * unit.vector_eff)
    scale = unit.elem_bytes / n.itemsize if n.itemsize == 4 else 1.0  # float tensors change precision
    memory = n.bytes_total * scale / unit.bandwidth_Bps
    return NodeTime(n.name, n.op_type, n.block(block_depth), compute, memory, unit.launch_s)


@dataclass(frozen=True)
class GraphTime:
    """All node times of one graph on one unit plus the per-inference overhead (seconds)."""

    unit: ComputeUnit
    nodes: tuple[NodeTime, ...]
    overhead_s: float

    @property
    def total_s(self) -> float:
        return sum(t.total_s for t in self.nodes) + self.overhead_s

    @property
    def kernels(self) -> int:
        return sum(1 for t in self.nodes if t.launch_s > 0)

    def by(self, key: str = "block") -> dict[str, float]:
        """Seconds per ``block`` or ``op_type``, largest first."""
        out: dict[str, float] = {}
        for t in self.nodes:
            k = t.block if key == "block" else t.op_type
            out[k] = out.get(k, 0.0) + t.total_s
        return dict(sorted(out.items(), key=lambda kv: -kv[1]))

    def bound_share(self) -> dict[str, float]:
        """Fraction of the node time spent in compute-bound / memory-bound / launch-dominated nodes."""
        tot = sum(t.total_s for t in self.nodes) or 1.0
        share = {"compute": 0.0, "memory": 0.0, "launch": 0.0}
        for t in self.nodes:
            if t.bound == "none":
                continue
            share[t.bound] += max(t.compute_s, t.memory_s) / tot
            share["launch"] += t.launch_s / tot
        return share


def simulate_graph(gc: GraphCount, unit: ComputeUnit, block_depth: int = 1) -> GraphTime:
    """Roofline of every node of a counted graph on one unit."""
    return GraphTime(unit, tuple(node_time(n, unit, block_depth) for n in gc.nodes), unit.inference_overhead_s)

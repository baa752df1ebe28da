"""The one table of platform constants behind the simulated Snapdragon 820A timing (issue 6).

Every number the simulator uses is a :class:`Constant` here, with its unit, where it comes from and how
sure we are of it. **Efficiency factors are parameters, derived from published microbenchmarks where
there are any, and never tuned to reproduce the paper's 27.3 ms / 45 ms.** Override any of them with
``linemark profile --sim 820a --set KEY=VALUE`` to see how sensitive a result is.

Confidence levels: ``high`` = vendor specification or arithmetic from one; ``medium`` = widely reported
or measured by third parties; ``low`` = our assumption, order of magnitude only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

from linemark.errors import ConfigError


@dataclass(frozen=True)
class Constant:
    key: str
    value: float
    unit: str
    what: str
    source: str
    confidence: str  # "high" | "medium" | "low"


_TABLE: tuple[Constant, ...] = (
    # --- Adreno 530 GPU
    Constant("gpu_clock_hz", 624e6, "Hz", "Adreno 530 GPU clock",
             "Qualcomm Snapdragon 820 specification (624 MHz)", "high"),
    Constant("gpu_alus", 256, "ALUs", "Adreno 530 FP32 ALUs",
             "third-party architecture reviews (Qualcomm does not publish it)", "medium"),
    Constant("gpu_fp32_peak_flops", 500e9, "FLOP/s", "Adreno 530 nominal fp32 peak",
             "public nominal figure (~500 GFLOPS; 256 ALU x 2 FMA x 624 MHz gives 320 GFLOPS, "
             "a microbenchmark measured ~256 GFLOPS peak)", "medium"),
    Constant("gpu_fp16_rate", 2.0, "x fp32", "fp16 throughput relative to fp32 (packed half)",
             "Adreno 5xx packed fp16 runs at twice the fp32 rate (Qualcomm Adreno OpenCL guidance; not measured here)", "medium"),
    Constant("gpu_dense_efficiency", 0.15, "fraction", "fraction of peak reached by Conv/MatMul kernels",
             "SGEMM microbenchmark ~75 GFLOPS / 500 nominal = 0.15 (issue 6 gives 15-30% in practice)", "medium"),
    Constant("gpu_vector_efficiency", 0.15, "fraction", "fraction of peak reached by elementwise kernels",
             "assumed equal to dense; these kernels are memory bound anyway", "low"),
    Constant("gpu_launch_s", 20e-6, "s", "per-kernel launch/dispatch overhead (OpenCL enqueue)",
             "typical mobile OpenCL enqueue 10-50 us; mid value", "low"),
    Constant("gpu_inference_overhead_s", 0.5e-3, "s", "per-inference fixed cost (buffer map/unmap, sync)",
             "assumption", "low"),
    # --- Hexagon 680 DSP with HVX
    Constant("hvx_units", 2, "units", "HVX 1024-bit vector contexts usable at once",
             "Qualcomm Hot Chips 27 (2015), Hexagon 680 (2 x 1024-bit HVX)", "high"),
    Constant("hvx_int8_macs_per_cycle", 256, "MAC/cycle/unit", "8x8-bit multiplies per cycle per HVX unit",
             "public figure quoted in issue 6 (about 256 per cycle per unit); not verified against a Qualcomm document", "medium"),
    Constant("hvx_clock_hz", 500e6, "Hz", "HVX issue rate (one thread slot of the 4-thread core)",
             "press coverage of Hot Chips 27: scalar threads at 500 MHz each ('2 GHz equivalent'); "
             "the HVX clock is not published. Cross-check: 2 x 256 x 2 x 0.5 GHz = 0.51 TOPS int8, which "
             "with the GPU's ~0.5-1 TFLOPS is consistent with the paper's 1.2 TOPS platform figure", "low"),
    Constant("hvx_dense_efficiency", 0.3, "fraction", "fraction of HVX peak reached by int8 Conv/MatMul",
             "assumption: hand-written HVX conv libraries keep the vector slots busy a third of the time", "low"),
    Constant("hvx_vector_efficiency", 0.3, "fraction", "fraction of HVX peak for elementwise int8 ops",
             "assumption", "low"),
    Constant("hvx_launch_s", 5e-6, "s", "per-op overhead inside one offloaded graph",
             "assumption (graph runs on the DSP; no per-op RPC)", "low"),
    Constant("hvx_inference_overhead_s", 1.0e-3, "s", "per-inference FastRPC call + cache maintenance",
             "assumption: FastRPC round trips are ~0.3-1 ms", "low"),
    # --- memory
    Constant("dram_bw_Bps", 29.8e9, "B/s", "LPDDR4-1866 theoretical bandwidth (2 x 32-bit channels)",
             "arithmetic: 1866 MT/s x 16 B = 29.8 GB/s (Snapdragon 820 specification)", "high"),
    Constant("dram_efficiency", 0.6, "fraction", "sustained fraction of theoretical DRAM bandwidth",
             "typical mobile STREAM results are 50-70% of theoretical", "low"),
    # --- Kryo CPU
    Constant("kryo_big_hz", 2.15e9, "Hz", "Kryo performance cluster clock (2 cores)",
             "Snapdragon 820 specification (820A automotive: 2 x 2.15 GHz + 2 x 1.59 GHz)", "high"),
    Constant("kryo_little_hz", 1.59e9, "Hz", "Kryo efficiency cluster clock (2 cores)",
             "Snapdragon 820 specification", "high"),
    Constant("host_to_kryo_slowdown", 3.0, "x", "single-thread time on one 2.15 GHz Kryo core / on this host",
             "single-core benchmark ratios between a current x86 server core and Kryo are roughly 2.5-4x", "low"),
    # --- pipeline data-movement models
    Constant("camera_bytes_per_px_in", 1.5, "B/px", "camera frame as delivered (YUV420 / NV12)",
             "common automotive camera output format (assumption for the 820A rig)", "medium"),
    Constant("remap_lut_bytes_per_px", 6.0, "B/px", "stitch LUT per BEV pixel (CV_16SC2 map + CV_16UC1 weights)",
             "linemark.geometry.stitch uses cv2.remap on fixed-point maps", "high"),
    Constant("remap_taps", 4, "taps", "source texels read per output pixel (bilinear)", "bilinear sampling",
             "high"),
    Constant("remap_read_amplification", 2.0, "x", "cache-line waste of scattered fisheye reads",
             "assumption: fisheye remaps read rows at a slant, roughly half of each line is used", "low"),
    Constant("paper_detection_ms", 27.3, "ms", "paper: line landmark detection on the 820A",
             "paper §4.2.2 (Fig. 10)", "high"),
    Constant("paper_total_ms", 45.0, "ms", "paper: whole system per sample (upper bound)", "paper §4.2.2", "high"),
    Constant("realtime_budget_ms", 60.0, "ms", "real-time requirement per sample", "paper §4.2.2", "high"),
    Constant("paper_platform_tops", 1.2, "TOPS", "the paper's quoted platform compute", "paper §4.1.2", "high"),
)


@dataclass(frozen=True)
class Platform:
    """A named set of constants. ``values[key]`` is the value; ``table`` documents each one."""

    name: str
    table: tuple[Constant, ...]

    @property
    def values(self) -> dict[str, float]:
        return {c.key: c.value for c in self.table}

    def __getitem__(self, key: str) -> float:
        for c in self.table:
            if c.key == key:
                return c.value
        raise KeyError(key)

    def with_overrides(self, overrides: Mapping[str, float], source: str = "--set") -> Platform:
        """A copy with some values replaced (marked 'user override'); unknown keys are a ConfigError."""
        keys = {c.key for c in self.table}
        bad = sorted(set(overrides) - keys)
        if bad:
            raise ConfigError(f"{source}: unknown platform constant {bad[0]!r}; known: {', '.join(sorted(keys))}")
        table = tuple(replace(c, value=float(overrides[c.key]), source="user override", confidence="user")
                      if c.key in overrides else c for c in self.table)
        return Platform(self.name, table)

    def markdown(self) -> str:
        rows = ["| key | value | unit | what | source | confidence |", "|---|---|---|---|---|---|"]
        rows += [f"| `{c.key}` | {c.value:g} | {c.unit} | {c.what} | {c.source} | {c.confidence} |" for c in self.table]
        return "\n".join(rows)


PLATFORMS: dict[str, Platform] = {"820a": Platform("Qualcomm Snapdragon 820A", _TABLE)}


def get_platform(name: str) -> Platform:
    try:
        return PLATFORMS[name.lower()]
    except KeyError:
        raise ConfigError(f"unknown platform {name!r}; choose one of {', '.join(PLATFORMS)}") from None


def parse_overrides(items: list[str] | None) -> dict[str, float]:
    """``["dram_efficiency=0.5", ...]`` -> dict; ConfigError naming the bad item."""
    out: dict[str, float] = {}
    for item in items or []:
        key, sep, val = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[key.strip()] = float(val)
        except ValueError:
            raise ConfigError(f"--set {item!r}: expected KEY=NUMBER") from None
    return out

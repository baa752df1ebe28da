"""The whole-pipeline simulated timing on the Snapdragon 820A (SIMULATED — a model, not a measurement).

Per stage (issue 6, paper §4.2.2 Fig. 10):

* ``decode``: camera frames (YUV420) converted to RGB: memory traffic of 4 camera images at sustained DRAM
  bandwidth;
* ``stitch``: the BEV remap, memory bound: per BEV pixel the LUT, ``remap_taps`` source texels (times a
  read amplification for scattered fisheye reads) and the RGB output;
* ``preprocess``: resize + normalise the network inputs: read the RGB images, write the input tensors at
  the unit's precision;
* ``inference``: the per-node roofline of the exported ONNX graph (:mod:`linemark.profile.roofline`);
* ``postprocess``, ``fitting``, ``backend``, ``publish``: CPU code, the median measured on this host
  scaled to one 2.15 GHz Kryo core by ``host_to_kryo_slowdown`` (absent when no measurement exists).

``detection`` (the paper's 27.3 ms "line landmark detection") = preprocess + inference + postprocess +
fitting + backend; ``total`` (the paper's < 45 ms) = all stages.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from linemark.profile.opcount import GraphCount
from linemark.profile.platforms import Platform
from linemark.profile.roofline import GraphTime, compute_units, simulate_graph

NUM_VIEWS = 4
CPU_STAGES = ("postprocess", "fitting", "backend", "publish")
DETECTION_STAGES = ("preprocess", "inference", "postprocess", "fitting", "backend")


@dataclass(frozen=True)
class StageSim:
    """One simulated stage: ``ms`` (None when it could not be modelled) and how it was obtained."""

    name: str
    ms: float | None
    model: str


@dataclass(frozen=True)
class PipelineSim:
    """Simulated per-frame timing of one network configuration on one unit."""

    config: str
    unit: str
    macs: int
    weight_bytes: int
    fisheye_size: tuple[int, int]  # network input (W, H)
    bev_size: tuple[int, int]  # (H, W)
    stages: tuple[StageSim, ...]
    graph: GraphTime
    inference_ms_by_unit: dict[str, float]
    inference_ms_eff_x2: float = float("nan")  # sensitivity: the unit's dense efficiency doubled
    cpu_share: float = 1.0  # contention correction applied to the measured CPU stages
    notes: tuple[str, ...] = field(default=())

    def stage_ms(self, name: str) -> float:
        for s in self.stages:
            if s.name == name:
                return s.ms or 0.0
        return 0.0

    @property
    def detection_ms(self) -> float:
        return sum(self.stage_ms(s) for s in DETECTION_STAGES)

    @property
    def total_ms(self) -> float:
        return sum(s.ms or 0.0 for s in self.stages)


def _mem_ms(nbytes: float, p: Platform) -> float:
    return nbytes / (p["dram_bw_Bps"] * p["dram_efficiency"]) * 1e3


def simulate_pipeline(gc: GraphCount, platform: Platform, unit: str, *, config: str,
                      fisheye_size: tuple[int, int] | None, bev_size: tuple[int, int] | None,
                      camera_size: tuple[int, int] = (1280, 960),
                      measured_cpu_ms: Mapping[str, float] | None = None, cpu_share: float = 1.0,
                      block_depth: int = 1) -> PipelineSim:
    """Simulate one frame of the pipeline for the counted graph ``gc`` with the network on ``unit``.

    ``fisheye_size`` (W, H) and ``bev_size`` (H, W) are the network's inputs; ``camera_size`` (W, H) is
    what the cameras deliver (the paper's 1280x960); ``measured_cpu_ms`` maps CPU stages to host medians;
    ``cpu_share`` (<= 1) is the CPU share the measuring thread got (:class:`MeasuredProfile`), used to
    remove the contention from busy-machine wall times before scaling to the Kryo core.
    """
    units = compute_units(platform)
    u = units[unit]
    graph = simulate_graph(gc, u, block_depth)
    cw, ch = camera_size
    fw, fh = fisheye_size or (0, 0)  # unknown input size (dynamic graph): that part of the traffic is omitted
    bh, bw = bev_size or (0, 0)
    cam_px = NUM_VIEWS * cw * ch
    stages: list[StageSim] = []
    dec_bytes = cam_px * (platform["camera_bytes_per_px_in"] + 3)
    stages.append(StageSim("decode", _mem_ms(dec_bytes, platform),
                           f"memory: {NUM_VIEWS} x {cw}x{ch} YUV420 -> RGB, {dec_bytes / 1e6:.1f} MB"))
    per_px = (platform["remap_lut_bytes_per_px"] + platform["remap_taps"] * 3 * platform["remap_read_amplification"]
              + 3)
    st_bytes = bh * bw * per_px
    stages.append(StageSim("stitch", _mem_ms(st_bytes, platform),
                           f"memory-bound remap: {bh}x{bw} BEV x {per_px:.0f} B/px = {st_bytes / 1e6:.1f} MB"))
    pre_bytes = cam_px * 3 + NUM_VIEWS * 3 * fw * fh * u.elem_bytes + bh * bw * 3 * (1 + u.elem_bytes)
    stages.append(StageSim("preprocess", _mem_ms(pre_bytes, platform),
                           f"memory: resize+normalise to {u.elem_bytes}-byte tensors, {pre_bytes / 1e6:.1f} MB"))
    stages.append(StageSim("inference", graph.total_s * 1e3,
                           f"roofline: {graph.kernels} kernels on {u.label}"))
    slow = platform["host_to_kryo_slowdown"]
    share = cpu_share if math.isfinite(cpu_share) and 0 < cpu_share < 1 else 1.0
    for name in CPU_STAGES:
        host = None if measured_cpu_ms is None else measured_cpu_ms.get(name)
        if host is None or not math.isfinite(host):
            stages.append(StageSim(name, None, "CPU stage: not measured on this host (run without --no-measure)"))
        else:
            corr = f" x CPU share {share:.2f} (contention removed)" if share < 1 else ""
            stages.append(StageSim(name, host * share * slow,
                                   f"CPU: host median {host:.2f} ms{corr} x {slow:g} (one Kryo core at 2.15 GHz)"))
    by_unit = {k: simulate_graph(gc, v, block_depth).total_s * 1e3 for k, v in units.items()}
    eff_key = "hvx_dense_efficiency" if unit.startswith("dsp") else "gpu_dense_efficiency"
    doubled = platform.with_overrides({eff_key: min(1.0, 2 * platform[eff_key])}, "sensitivity")
    eff_x2_ms = simulate_graph(gc, compute_units(doubled)[unit], block_depth).total_s * 1e3
    sim = PipelineSim(config=config, unit=unit, macs=gc.total_macs, weight_bytes=gc.total_weight_bytes,
                      fisheye_size=(fw, fh), bev_size=(bh, bw), stages=tuple(stages),
                      graph=graph, inference_ms_by_unit=by_unit, inference_ms_eff_x2=eff_x2_ms,
                      cpu_share=share)
    return PipelineSim(**{**sim.__dict__, "notes": tuple(explain(sim, platform))})


def explain(sim: PipelineSim, p: Platform) -> list[str]:
    """Plain-language comparison with the paper's 27.3 ms / 45 ms and the 60 ms budget (model output)."""
    det, tot = sim.detection_ms, sim.total_ms
    paper_det, paper_tot, budget = p["paper_detection_ms"], p["paper_total_ms"], p["realtime_budget_ms"]
    gmac = sim.macs / 1e9
    notes = [f"{sim.config}: {gmac:.1f} GMAC/frame; simulated detection {det:.1f} ms (paper {paper_det:g} ms), "
             f"total {tot:.1f} ms (paper < {paper_tot:g} ms, budget {budget:g} ms) on {sim.graph.unit.label}."]
    tops = p["paper_platform_tops"] * 1e12
    inf = sim.stage_ms("inference")
    cpu = sum(sim.stage_ms(s) for s in ("postprocess", "fitting", "backend"))
    # what the network may take: the paper's detection time minus our other detection stages, or all of
    # it when those alone already exceed it
    room = paper_det - (det - inf)
    if room <= 0:
        room = paper_det
        corr = f" x CPU share {sim.cpu_share:.2f}" if sim.cpu_share < 1 else ""
        notes.append(f"The CPU stages alone (postprocess + fitting + backend = {cpu:.1f} ms: host medians{corr} x "
                     f"{p['host_to_kryo_slowdown']:g}) exceed the paper's {paper_det:g} ms; below, the network "
                     f"is given all {paper_det:g} ms.")
    if inf > 2 * room:
        ideal_ms = 2 * sim.macs / tops * 1e3
        if ideal_ms > paper_det:
            notes.append(f"Even at the paper's own {p['paper_platform_tops']:g} TOPS with 100% utilisation, "
                         f"{gmac:.0f} GMAC (= {2 * gmac:.0f} G ops) take {ideal_ms:.0f} ms, "
                         f"{ideal_ms / paper_det:.0f}x the paper's {paper_det:g} ms: the paper cannot have run "
                         "this configuration; it must have used smaller inputs, narrower layers or int8.")
        r = room / inf  # MACs (hence roofline time, approx.) scale with pixels and with width^2
        sc = math.sqrt(r)
        fw, fh = sim.fisheye_size
        bh, bw = sim.bev_size
        notes.append(f"To fit {room:.1f} ms on {sim.graph.unit.label} the network needs ~{r:.3f}x the work: "
                     f"inputs scaled by {sc:.2f} per side (fisheye ~{int(fw * sc)}x{int(fh * sc)}, "
                     f"BEV ~{int(bh * sc)}x{int(bw * sc)}) or all layer widths x{sc:.2f} (approximation: "
                     "MACs scale with pixels and with width squared; fixed overheads ignored).")
        fit_gmac = room * 1e-3 * tops / 2 / 1e9
        if fit_gmac < gmac:
            s_ideal = math.sqrt(fit_gmac / gmac)
            notes.append(f"Even at 100% of {p['paper_platform_tops']:g} TOPS, {room:.1f} ms allow "
                         f"~{fit_gmac:.0f} GMAC ({100 * fit_gmac / gmac:.1f}% of this config): inputs "
                         f"x{s_ideal:.2f} per side or widths x{s_ideal:.2f}.")
        dsp = sim.inference_ms_by_unit.get("dsp-int8")
        if dsp is not None:
            notes.append(f"int8 on the Hexagon DSP (simulated {dsp:.0f} ms inference) "
                         + ("would fit." if dsp <= room else "does not close the gap on its own."))
        best = min(sim.inference_ms_by_unit, key=sim.inference_ms_by_unit.get)
        notes.append("Simulated inference per unit: " + ", ".join(
            f"{k} {v:.0f} ms" for k, v in sim.inference_ms_by_unit.items()) + f" (fastest: {best}).")
    elif 0 < inf <= room:
        notes.append(f"The network ({inf:.1f} ms) fits the {room:.1f} ms the paper's detection time leaves it.")
    elif inf > room:
        notes.append(f"The network ({inf:.1f} ms) is {inf / room:.1f}x the {room:.1f} ms the paper's detection time "
                     f"leaves it; inputs x{math.sqrt(room / inf):.2f} per side would fit.")
    if tot <= budget:
        notes.append(f"Fits the {budget:g} ms budget with {budget - tot:.1f} ms to spare.")
    else:
        notes.append(f"Over the {budget:g} ms budget by {tot - budget:.1f} ms.")
    if inf > 0 and math.isfinite(sim.inference_ms_eff_x2):
        notes.append(f"Sensitivity: with the dense-kernel efficiency doubled, inference is "
                     f"{sim.inference_ms_eff_x2:.1f} ms instead of {inf:.1f} ms.")
    st = sim.stage_ms("stitch")
    if st < 0.25 * (paper_tot - paper_det):
        notes.append(f"Stitching as a memory-bound LUT remap costs {st:.1f} ms here, far less than the "
                     f"~{paper_tot - paper_det:.0f} ms left for it in the paper's {paper_tot:g} ms: the paper's "
                     "stitching was probably not a precomputed-LUT remap on the GPU (per-pixel projection or "
                     "full-resolution undistortion on the CPU would explain it).")
    return notes

"""Text tables and the JSON document of a profile (read by the studio's profiler panel).

The JSON schema (``schema: "linemark.profile/1"``) is documented in ``docs/profiler.md``. Everything under
``simulated`` carries :data:`~linemark.profile.SIM_LABEL`; ``measured`` is what ran on this machine.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from linemark.profile import SIM_LABEL
from linemark.profile.measure import STAGES, MeasuredProfile
from linemark.profile.opcount import GraphCount
from linemark.profile.platforms import Platform
from linemark.profile.simulate import PipelineSim

SCHEMA = "linemark.profile/1"
MEASURED_LABEL = "MEASURED on this machine"


def _f(x: float | None, nd: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    out = [line.format(*header), "  ".join("-" * w for w in widths)]
    out += [line.format(*map(str, r)) for r in rows]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------ measured
def measured_table(mp: MeasuredProfile) -> str:
    rows = [[name, _f(s.median_ms), _f(s.p95_ms), _f(s.max_ms)] for name, s in mp.stages.items()]
    head = (f"{MEASURED_LABEL}: {mp.host.get('cpu')} ({mp.host.get('cores')} cores, load {mp.host.get('loadavg_1m')}), "
            f"model {mp.model}, "
            f"{mp.frames} frames after {mp.warmup} warm-up, wall {mp.wall_s:.1f} s, peak RSS {mp.peak_rss_mb:.0f} MiB")
    load, cores = mp.host.get("loadavg_1m"), mp.host.get("cores") or 1
    if load is not None and load > cores:
        head += (f"\nwarning: load average {load:g} on {cores} cores: other processes compete for the CPU and "
                 f"inflate these wall times (this thread got {mp.main_thread_cpu_share:.0%} of a core; the "
                 "simulated CPU stages remove that share)")
    return head + "\n" + _table(["stage", "median ms", "p95 ms", "max ms"], rows)


def measured_json(mp: MeasuredProfile) -> dict[str, Any]:
    return {"label": MEASURED_LABEL, "host": mp.host, "model": mp.model, "frames": mp.frames,
            "warmup": mp.warmup, "wall_s": mp.wall_s, "peak_rss_mb": mp.peak_rss_mb,
            "main_thread_cpu_share": mp.main_thread_cpu_share,
            "stages": {k: v.to_dict() for k, v in mp.stages.items()}}


# ----------------------------------------------------------------------------------------- simulated
def sim_table(sims: Mapping[str, PipelineSim], platform: Platform) -> str:
    """The configurations side by side: per-stage ms, detection/total vs the paper and the budget."""
    names = list(sims)
    any_sim = next(iter(sims.values()))
    rows = [["GMAC / frame", *[f"{sims[n].macs / 1e9:.2f}" for n in names]],
            ["weights MB (fp32)", *[f"{sims[n].weight_bytes / 1e6:.1f}" for n in names]],
            ["fisheye in (WxH)", *["x".join(map(str, sims[n].fisheye_size)) for n in names]],
            ["BEV in (HxW)", *["x".join(map(str, sims[n].bev_size)) for n in names]]]
    for st in STAGES:
        rows.append([f"{st} ms", *[_f(next((s.ms for s in sims[n].stages if s.name == st), None)) for n in names]])
    rows.append(["detection ms", *[_f(sims[n].detection_ms) for n in names]])
    rows.append(["total ms", *[_f(sims[n].total_ms) for n in names]])
    for unit in any_sim.inference_ms_by_unit:
        rows.append([f"  inference on {unit}", *[_f(sims[n].inference_ms_by_unit[unit]) for n in names]])
    ref = (f"paper (§4.2.2): detection {platform['paper_detection_ms']:g} ms, total < {platform['paper_total_ms']:g} ms; "
           f"real-time budget {platform['realtime_budget_ms']:g} ms")
    verdict = ["fits 60 ms budget", *["yes" if sims[n].total_ms <= platform["realtime_budget_ms"] else "NO"
                                      for n in names]]
    rows.append(verdict)
    head = f"{SIM_LABEL}\n{platform.name}, network on {any_sim.graph.unit.label}; {ref}"
    return head + "\n" + _table(["", *names], rows)


def blocks_table(sim: PipelineSim, top: int = 12) -> str:
    """Per block and per op type of one configuration's inference (simulated ms, % of inference)."""
    inf = sim.graph.total_s or 1.0
    blocks = list(sim.graph.by("block").items())[:top]
    ops = list(sim.graph.by("op_type").items())[:top]
    n = max(len(blocks), len(ops))
    rows = []
    for i in range(n):
        b = blocks[i] if i < len(blocks) else ("", None)
        o = ops[i] if i < len(ops) else ("", None)
        rows.append([b[0], "" if b[1] is None else f"{b[1] * 1e3:.2f}", "" if b[1] is None else f"{100 * b[1] / inf:.0f}%",
                     o[0], "" if o[1] is None else f"{o[1] * 1e3:.2f}", "" if o[1] is None else f"{100 * o[1] / inf:.0f}%"])
    share = sim.graph.bound_share()
    head = (f"{SIM_LABEL}: {sim.config} inference on {sim.graph.unit.label} = {sim.graph.total_s * 1e3:.2f} ms "
            f"({sim.graph.kernels} kernels; time in compute-bound {100 * share['compute']:.0f}%, "
            f"memory-bound {100 * share['memory']:.0f}%, launch {100 * share['launch']:.0f}%)")
    return head + "\n" + _table(["block", "ms", "%", "op type", "ms", "%"], rows)


def portable_source(source: str) -> str:
    """A graph's file as the JSON names it: relative to the package for a shipped model
    (``linemark/models/small.onnx``), else the bare file name (the weight-less exports live in a
    per-user cache): a profile JSON names no folder of the machine that wrote it, so it can ship."""
    p = Path(str(source))
    pkg = Path(__file__).resolve().parents[1]
    try:
        return str(Path("linemark") / p.resolve().relative_to(pkg))
    except (ValueError, OSError):
        return p.name


def sim_config_json(sim: PipelineSim, gc: GraphCount) -> dict[str, Any]:
    cnt = gc.group("block")
    return {
        "label": SIM_LABEL, "source": portable_source(gc.source), "unit": sim.unit, "unit_label": sim.graph.unit.label,
        "gmac": sim.macs / 1e9, "weights_mb": sim.weight_bytes / 1e6, "traffic_mb": gc.total_bytes / 1e6,
        "fisheye_size": list(sim.fisheye_size), "bev_size": list(sim.bev_size),
        "stages": {s.name: {"ms": s.ms, "model": s.model} for s in sim.stages},
        "detection_ms": sim.detection_ms, "total_ms": sim.total_ms,
        "inference_ms_by_unit": sim.inference_ms_by_unit, "inference_ms_eff_x2": sim.inference_ms_eff_x2,
        "cpu_share": sim.cpu_share,
        "blocks": {k: {"ms": v * 1e3, "gmac": cnt.get(k, {}).get("macs", 0) / 1e9,
                       "mb": cnt.get(k, {}).get("bytes", 0) / 1e6} for k, v in sim.graph.by("block").items()},
        "op_types": {k: {"ms": v * 1e3} for k, v in sim.graph.by("op_type").items()},
        "bound_share": sim.graph.bound_share(), "kernels": sim.graph.kernels,
        "notes": list(sim.notes), "count_issues": gc.issues,
    }


def simulated_json(sims: Mapping[str, PipelineSim], counts: Mapping[str, GraphCount],
                   platform: Platform) -> dict[str, Any]:
    return {
        "label": SIM_LABEL, "platform": platform.name,
        "unit": next(iter(sims.values())).unit if sims else None,
        "reference": {"paper_detection_ms": platform["paper_detection_ms"],
                      "paper_total_ms": platform["paper_total_ms"],
                      "realtime_budget_ms": platform["realtime_budget_ms"]},
        "constants": [c.__dict__ for c in platform.table],
        "configs": {name: sim_config_json(sim, counts[name]) for name, sim in sims.items()},
    }


def profile_json(measured: MeasuredProfile | None, simulated: dict[str, Any] | None) -> dict[str, Any]:
    """The whole document; either half may be ``None`` (not run)."""
    return {"schema": SCHEMA, "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "measured": None if measured is None else measured_json(measured), "simulated": simulated}


def dumps(doc: Mapping[str, Any]) -> str:
    """JSON text; NaN/inf become null so browsers can parse it."""
    def clean(o: Any) -> Any:
        if isinstance(o, float):
            return o if math.isfinite(o) else None
        if isinstance(o, Mapping):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        return o
    return json.dumps(clean(doc), indent=2, ensure_ascii=False) + "\n"


def sim_markdown(sims: Mapping[str, PipelineSim], platform: Platform) -> str:
    """The side-by-side table as Markdown (for notes and docs)."""
    names = list(sims)
    any_sim = next(iter(sims.values()))
    rows = [f"**{SIM_LABEL}** — {platform.name}, network on {any_sim.graph.unit.label}", "",
            "| | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names),
            "| GMAC / frame | " + " | ".join(f"{sims[n].macs / 1e9:.2f}" for n in names) + " |",
            "| fisheye in (WxH) / BEV in (HxW) | " + " | ".join(
                f"{'x'.join(map(str, sims[n].fisheye_size))} / {'x'.join(map(str, sims[n].bev_size))}" for n in names) + " |"]
    for st in STAGES:
        rows.append(f"| {st} ms | " + " | ".join(
            _f(next((s.ms for s in sims[n].stages if s.name == st), None)) for n in names) + " |")
    rows.append("| **detection ms** (paper 27.3) | " + " | ".join(f"**{_f(sims[n].detection_ms)}**" for n in names) + " |")
    rows.append("| **total ms** (paper < 45) | " + " | ".join(f"**{_f(sims[n].total_ms)}**" for n in names) + " |")
    for unit in any_sim.inference_ms_by_unit:
        rows.append(f"| inference on {unit} ms | " + " | ".join(_f(sims[n].inference_ms_by_unit[unit]) for n in names) + " |")
    rows.append(f"| fits {platform['realtime_budget_ms']:g} ms | " + " | ".join(
        "yes" if sims[n].total_ms <= platform["realtime_budget_ms"] else "**no**" for n in names) + " |")
    return "\n".join(rows)


def measured_markdown(mp: MeasuredProfile) -> str:
    rows = [f"**{MEASURED_LABEL}** — {mp.host.get('cpu')} ({mp.host.get('cores')} cores, 1-min load "
            f"{mp.host.get('loadavg_1m')}), {mp.model}, {mp.frames} frames after {mp.warmup} warm-up, "
            f"peak RSS {mp.peak_rss_mb:.0f} MiB, main thread got {mp.main_thread_cpu_share:.0%} of a core", "",
            "| stage | median ms | p95 ms | max ms |", "|---|---:|---:|---:|"]
    rows += [f"| {k} | {_f(s.median_ms)} | {_f(s.p95_ms)} | {_f(s.max_ms)} |" for k, s in mp.stages.items()]
    return "\n".join(rows)


def profile_markdown(measured: MeasuredProfile | None, sims: Mapping[str, PipelineSim] | None,
                     platform: Platform | None) -> str:
    """Measured table, simulated side-by-side table and every configuration's notes, as Markdown."""
    parts = []
    if measured is not None:
        parts.append(measured_markdown(measured))
    if sims and platform is not None:
        parts.append(sim_markdown(sims, platform))
        for sim in sims.values():
            parts.append(f"*{sim.config}*:\n" + "\n".join(f"- {n}" for n in sim.notes))
    return "\n\n".join(parts) + "\n"

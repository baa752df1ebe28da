"""The Profile tab: per-stage times of the live pipeline (median, p95 over the frames computed so
far) and the simulated Snapdragon 820A table from ``linemark.profile``, against the 60 ms budget."""

from __future__ import annotations

import numpy as np

BUDGET_MS = 60.0


def stage_table(results) -> list[tuple[str, float, float, int]]:
    """(stage, median ms, p95 ms, count) over ``results``' ``stage_ms``, in first-seen order."""
    acc: dict[str, list[float]] = {}
    for r in results:
        for k, v in (r.stage_ms or {}).items():
            if v is not None and np.isfinite(v):
                acc.setdefault(k, []).append(float(v))
    return [(k, float(np.median(v)), float(np.percentile(v, 95)), len(v)) for k, v in acc.items()]


def measured_markdown(results, budget_ms: float = BUDGET_MS) -> str:
    rows = stage_table(results)
    if not rows:
        return "*no frames computed yet*"
    out = ["| stage | median ms | p95 ms | n |", "|---|---:|---:|---:|"]
    out += [f"| {k} | {m:.1f} | {p:.1f} | {n} |" for k, m, p, n in rows]
    totals = [sum(v for v in (r.stage_ms or {}).values() if v is not None) for r in results if r.stage_ms]
    if totals:
        med, p95 = float(np.median(totals)), float(np.percentile(totals, 95))
        verdict = "within" if p95 <= budget_ms else "over"
        out.append(f"| **total** | **{med:.1f}** | **{p95:.1f}** | {len(totals)} |")
        out.append(f"\nThis machine (CPU): p95 total {p95:.1f} ms, {verdict} the {budget_ms:.0f} ms budget.")
    return "\n".join(out)


class ProfilerPanel:
    def __init__(self, gui, session):
        self.session = session
        gui.add_markdown(f"**Measured** (live pipeline, run shown) · budget {BUDGET_MS:.0f} ms/frame")
        self.measured = gui.add_markdown("")
        gui.add_markdown("**Simulated Snapdragon 820A** (SIMULATED from op counts, not measured)")
        self.simulated = gui.add_markdown(session.app.simulated_820a_markdown())
        self.simulate = gui.add_button("Run the 820A simulation (linemark profile --sim 820a, minutes)")
        self.simulate.on_click(lambda ev: session.app.post_simulate(session))
        self._n = -1
        self._sim_text = self.simulated.content

    def update(self, session) -> None:
        app = session.app
        sim = app.simulated_820a_markdown()
        if sim != self._sim_text:
            self._sim_text = sim
            self.simulated.content = sim
        n = app.worker.progress(session.state.run)
        if n == self._n or (n % 10 and n != len(app.source) and self._n >= 0 and n - self._n < 10):
            return
        self._n = n
        self.measured.content = measured_markdown(app.worker.results(session.state.run))


def make_profiler_panel(gui, session) -> ProfilerPanel:
    return ProfilerPanel(gui, session)


def _find_profile_json():
    """A profiler JSON with a 'simulated' section: $LINEMARK_PROFILE_JSON, else one shipped in linemark/models."""
    import json
    import os
    from importlib import resources
    from pathlib import Path

    cands = []
    if os.environ.get("LINEMARK_PROFILE_JSON"):
        cands.append(Path(os.environ["LINEMARK_PROFILE_JSON"]))
    try:
        cands += sorted(Path(str(p)) for p in resources.files("linemark").joinpath("models").iterdir()
                        if p.name.endswith(".json"))
    except (FileNotFoundError, NotADirectoryError, ModuleNotFoundError):
        pass
    for p in cands:
        try:
            d = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(d, dict) and isinstance(d.get("simulated"), dict):
            return p, d
    return None, None


def simulated_markdown(doc: dict | None = None, source: str = "") -> str:
    """The simulated 820A per-stage table of a profiler JSON document (``linemark.profile.report``)."""
    if doc is None:
        path, doc = _find_profile_json()
        source = str(path) if path else ""
    if not doc or not isinstance(doc.get("simulated"), dict):
        return ("*no simulated profile found* — run the profiler (`linemark profile`) and point "
                "`LINEMARK_PROFILE_JSON` at its JSON output")
    sim = doc["simulated"]
    configs = sim.get("configs") or {}
    if not configs:
        return "*the profile JSON has no simulated configurations*"
    names = list(configs)
    stages: list[str] = []
    for c in configs.values():
        for st in (c.get("stages") or {}):
            if st not in stages:
                stages.append(st)

    def f(x):
        return "–" if x is None else f"{float(x):.1f}"

    ref = sim.get("reference") or {}
    budget = float(ref.get("realtime_budget_ms", BUDGET_MS))
    out = [f"{sim.get('label', 'SIMULATED')} · {sim.get('platform', '')}", "",
           "| stage | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for st in stages:
        out.append(f"| {st} | " + " | ".join(f((configs[n].get("stages") or {}).get(st, {}).get("ms")) for n in names) + " |")
    out.append("| **detection** | " + " | ".join(f(configs[n].get("detection_ms")) for n in names) + " |")
    out.append("| **total** | " + " | ".join(f(configs[n].get("total_ms")) for n in names) + " |")
    out.append(f"| fits {budget:.0f} ms | " + " | ".join(
        "yes" if (configs[n].get("total_ms") or 1e9) <= budget else "**NO**" for n in names) + " |")
    if ref:
        out.append(f"\npaper: detection {ref.get('paper_detection_ms')} ms, total < {ref.get('paper_total_ms')} ms")
    if source:
        out.append(f"\nsource: `{source}`")
    return "\n".join(out)

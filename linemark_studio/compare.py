"""The Compare tab: two runs of the same sequence (default: filtering on = A, off = B), side by side
in the BEV (view "compare") and as per-frame curves of sigma, dC0 and dC1; plus the button that
opens Rerun's own web viewer on this session's recording of both runs.
"""

from __future__ import annotations

import numpy as np
from viser import uplot

from linemark_studio.params_panel import make_params_panel

CURVES = (("sigma", "max sigma per frame (px)"), ("dC0", "dC0 = |slope error| vs GT (px/px)"),
          ("dC1", "dC1 = |intercept error| vs GT (BEV px)"))
COLORS = {"A": "#1f77b4", "B": "#d62728"}


class ComparePanel:
    def __init__(self, gui, session):
        self.session = session
        app = session.app
        self.gui = gui
        self.params_b = make_params_panel(gui, app, "B", "Run B parameters", owner=session)
        self.plots = {}
        self._key = None
        for key, title in CURVES:
            x = np.zeros(1)
            self.plots[key] = gui.add_uplot(
                (x, x, x), (uplot.Series(label="frame"), uplot.Series(label="A", stroke=COLORS["A"], width=2),
                            uplot.Series(label="B", stroke=COLORS["B"], width=2)),
                title=title, aspect=2.0, scales={"x": {"time": False}})
        self.rerun_btn = gui.add_button("Open Rerun viewer (sigma, dC0/dC1 of A and B)")
        self.rerun_info = gui.add_markdown("")
        self.rerun_btn.on_click(lambda ev: app.post_rerun(session))

    def update(self, session) -> None:
        app = session.app
        prog = tuple(app.worker.progress(r) for r in ("A", "B"))
        key = prog + tuple(app.worker.params(r) for r in ("A", "B"))
        if key == self._key:
            return
        n_all = len(app.source)
        if (self._key is not None and session.state.playing and key[2:] == self._key[2:]
                and all(p < n_all for p in prog) and sum(prog) - sum(self._key[:2]) < 10):
            return  # while playing with the pipeline live: refresh the curves every 10 new frames
        self._key = key
        n = len(app.source)
        ma, mb = app.metrics("A"), app.metrics("B")
        k = max(1, max(app.worker.progress("A"), app.worker.progress("B")))
        x = np.arange(k, dtype=np.float64)
        for name, _ in CURVES:
            a = np.nan_to_num(ma[name][:k], nan=0.0)
            b = np.nan_to_num(mb[name][:k], nan=0.0)
            self.plots[name].data = (x, a, b)
        if app.rerun_url:
            self.rerun_info.content = f"Rerun viewer: [{app.rerun_url}]({app.rerun_url}) · recording `{app.rerun_path}`"
        del n


def make_compare_panel(gui, session) -> ComparePanel:
    return ComparePanel(gui, session)

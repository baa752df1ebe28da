"""Pipeline parameter widgets of one run (shared by all clients: a change re-runs that run for everyone).

Perception, filtering on/off, sigma threshold, the three lambdas of sigma (paper eq. 10), scan
interval (Algorithm 1) and the vehicle box score threshold. Callbacks only post the change to the app, which hands it to
the worker (re-run from the first affected frame) and syncs the widgets of the other clients.
"""

from __future__ import annotations

from dataclasses import dataclass

PERCEPTIONS = ("auto", "net", "gt", "gt-noisy")


@dataclass
class ParamsPanel:
    run: str
    filtering: object
    sigma: object
    lam: tuple
    scan: object
    score: object
    owner: object = None
    perception: object = None

    def sync(self, params) -> None:
        """Show ``params`` (a StudioParams) without firing callbacks (server-side writes don't)."""
        self.filtering.value = bool(params.filtering)
        if self.perception is not None:
            self.perception.value = params.perception
        self.sigma.value = float(params.sigma_threshold)
        for h, v in zip(self.lam, params.lambdas, strict=True):
            h.value = float(v)
        self.scan.value = int(params.scan_interval_px)
        self.score.value = float(params.score_threshold)


def make_params_panel(gui, app, run: str, title: str, owner=None) -> ParamsPanel:
    p = app.worker.params(run)
    with gui.add_folder(title):
        perception = gui.add_dropdown("Perception", PERCEPTIONS, initial_value=p.perception,
                                      hint="auto: the shipped network if present, else gt · gt: ground-truth oracle · "
                                           "gt-noisy: the oracle with seeded noise (shows what filtering does)")
        filtering = gui.add_checkbox("Filtering (Kalman backend)", p.filtering)
        sigma = gui.add_slider("Sigma threshold (px)", min=0.5, max=40.0, step=0.5, initial_value=p.sigma_threshold)
        lam = tuple(gui.add_number(f"lambda {i + 1}", initial_value=float(v), min=0.0, max=10.0, step=0.1)
                    for i, v in enumerate(p.lambdas))
        scan = gui.add_slider("Scan interval (px)", min=1, max=16, step=1, initial_value=p.scan_interval_px)
        score = gui.add_slider("Box score threshold", min=0.05, max=0.95, step=0.05, initial_value=p.score_threshold)
    panel = ParamsPanel(run, filtering, sigma, lam, scan, score, owner, perception)
    perception.on_update(lambda ev: app.post_params(run, perception=str(ev.target.value)))
    filtering.on_update(lambda ev: app.post_params(run, filtering=bool(ev.target.value)))
    sigma.on_update(lambda ev: app.post_params(run, sigma_threshold=float(ev.target.value)))
    for i, h in enumerate(lam):
        h.on_update(lambda ev, i=i: app.post_params(run, lambda_index=(i, float(ev.target.value))))
    scan.on_update(lambda ev: app.post_params(run, scan_interval_px=int(ev.target.value)))
    score.on_update(lambda ev: app.post_params(run, score_threshold=float(ev.target.value)))
    app.register_params_panel(panel)
    return panel

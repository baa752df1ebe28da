"""The Sequence tab: open another sequence from the folders under the command-line roots only."""

from __future__ import annotations

from dataclasses import dataclass

from linemark_studio.source import list_sequences


@dataclass
class SequencesPanel:
    choice: object
    path: object
    open: object
    info: object

    def refresh(self, app) -> None:
        roots = ", ".join(str(r) for r in app.roots) or "none (opening from the UI is off)"
        self.info.content = f"Roots: {roots}  \nOpen: **{app.source.name}** ({len(app.source)} frames)"


def make_sequences_panel(gui, session) -> SequencesPanel:
    app = session.app
    found = [str(p) for p in list_sequences(app.roots)] or ["(none under the roots)"]
    choice = gui.add_dropdown("Found", found, initial_value=found[0])
    path = gui.add_text("Path", "", hint="a sequence folder under one of the roots (relative or absolute)")
    btn = gui.add_button("Open sequence")
    roots = ", ".join(str(r) for r in app.roots) or "none (opening from the UI is off)"
    info = gui.add_markdown(f"Roots: {roots}  \nOpen: **{app.source.name}** ({len(app.source)} frames)")

    @btn.on_click
    def _(ev):
        target = str(path.value).strip() or str(choice.value)
        app.post_open(session, target)

    return SequencesPanel(choice, path, btn, info)

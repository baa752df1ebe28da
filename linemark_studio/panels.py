"""A client's GUI: the tabs (Inspect, Annotate, Compare, Profile, Sequence), the timeline and the
hotkeys, wired so that every callback only posts an intent to the session.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from linemark_studio.annotate import TOOLS, AnnotatePanel, make_annotate_panel
from linemark_studio.timeline import TimelinePanel, make_timeline
from linemark_studio.views_bev import Overlays

# viser's camera already owns W/A/S/D/Q/E and the arrow keys, so frames step with N/P and PageDown/PageUp.
HOTKEYS = (
    ("Next frame", "N", None, ("step", 1)), ("Next frame (PageDown)", "pagedown", None, ("step", 1)),
    ("Previous frame", "P", None, ("step", -1)), ("Previous frame (PageUp)", "pageup", None, ("step", -1)),
    ("Play / pause", "space", None, ("play",)),
    ("Undo", "Z", "cmd/ctrl", ("edit_cmd", "undo")), ("Redo", "Y", "cmd/ctrl", ("edit_cmd", "redo")),
    ("Redo (shift)", "Z", "cmd/ctrl+shift", ("edit_cmd", "redo")),
    ("Finish line", "enter", None, ("edit_cmd", "finish")), ("Delete selected", "delete", None, ("edit_cmd", "delete")),
    ("Delete selected (backspace)", "backspace", None, ("edit_cmd", "delete")),
)


@dataclass
class Panels:
    session: object
    timeline: TimelinePanel
    annotate: AnnotatePanel
    inspect: dict = field(default_factory=dict)
    compare: object = None
    profiler: object = None
    sequences: object = None
    commands: list = field(default_factory=list)
    frame_info: object = None

    def update(self, dirty: set[str]) -> None:
        """Refresh the GUI parts that depend on state (runs inside the session's atomic block)."""
        s = self.session
        app, st = s.app, s.state
        tl = self.timeline
        if tl.slider.value != st.frame:
            tl.slider.value = st.frame
        opts = ("◀ Prev", "⏸ Pause" if st.playing else "▶ Play", "Next ▶")
        if tuple(tl.play.options) != opts:
            tl.play.options = opts
        n = len(app.source)
        fd = app.source.view(st.frame)
        res = s.result()
        lines = []
        lines.append(f"**{app.source.name}** · frame **{st.frame}** / {n - 1} · t = {fd.timestamp_s:.2f} s")
        if st.playing:
            want, got = float(tl.fps.value), s.play_rate()
            if got is not None:
                lines.append(f"playing at **{got:.1f}** frames/s of {want:.0f} asked"
                             + (" (the pipeline sets the pace: every frame is computed)" if got < 0.9 * want else ""))
        for run in app.worker.run_names:
            lines.append(f"run {run}: {app.worker.progress(run)}/{n} computed ({app.worker.params(run).label()})")
        if res is None:
            lines.append("*pipeline: computing this frame...*")
        else:
            acc = int(res.filtered_lines.accepted.sum())
            lines.append(f"lines: {len(res.raw_lines)} raw, {acc} accepted, {res.num_rejected} rejected · "
                         f"max sigma {res.max_sigma:.2f} · perception: {res.perception}")
        if fd.error:
            lines.append(f"**corrupt frame:** {fd.error}")
        err = app.store.error(st.frame)
        if err:
            lines.append(f"**label file unreadable (read-only):** {err}")
        if app.messages:
            lines.append("**messages:** " + " · ".join(app.messages[-3:]))
        text = "  \n".join(lines)
        if tl.status.content != text:
            tl.status.content = text
        if dirty & {"labels", "progress", "frame"}:
            lab = app.store.get(st.frame)
            self.annotate.progress.content = (
                f"**Progress** ({app.store.folder.name}): {app.store.progress().text()}  \n"
                f"this frame: {len(lab.lines)} lines, {len(lab.boxes)} boxes, {len(lab.strokes)} strokes, "
                f"review **{lab.review}**" + (f" ({lab.note})" if lab.note else "") + f" · rev {lab.revision}")
            tool_help = {"line": "click on the BEV to add vertices; Enter finishes the line",
                         "edit": "click selects · drag moves a vertex/box · shift+click inserts · Del deletes",
                         "brush": "drag on the BEV to paint the class", "eraser": "drag on the BEV to erase",
                         "box": "drag on a fisheye view to add a vehicle box"}[st.tool]
            sel = st.sel_line or st.sel_box or "none"
            self.annotate.status.content = f"tool **{st.tool}**: {tool_help}  \nselected: {sel}" + \
                (f" · drawing {st.drawing}" if st.drawing else "") + \
                (f"  \n*{s.remote_edit}*" if s.remote_edit else "") + \
                (f"  \n**last problem:** {s.last_error}" if s.last_error else "")
        if self.compare is not None and dirty & {"frame", "result", "gui"}:
            self.compare.update(s)
        if self.profiler is not None and dirty & {"frame", "result", "gui"}:
            self.profiler.update(s)


def build_panels(session) -> Panels:
    gui = session.client.gui
    app = session.app
    post = session.post
    gui.configure_theme(control_width="medium", show_logo=False, show_share_button=False, dark_mode=False)
    try:
        gui.main_panel.dock_right()
    except AttributeError:  # older viser: the theme's control layout does it
        pass
    tl = make_timeline(gui, len(app.source), order=0)

    @tl.slider.on_update
    def _(ev):
        if int(ev.target.value) != session.state.frame:
            post("goto", int(ev.target.value))

    @tl.play.on_click
    def _(ev):
        v = str(ev.target.value)
        if "Prev" in v:
            post("step", -1)
        elif "Next" in v:
            post("step", 1)
        else:
            post("play")

    @tl.next_flagged.on_click
    def _(ev):
        post("jump", "worst" if ev.target.value == "Worst" else "next")

    tabs = gui.add_tab_group(order=1)
    with tabs.add_tab("Inspect"):
        view = gui.add_dropdown("View", ("board", "bev", "compare", "3d"), initial_value="board",
                                hint="board: BEV + 4 fisheye views · bev: BEV only · compare: runs side by side · 3d: scene in metres")

        @view.on_update
        def _(ev):
            post("view", str(ev.target.value))

        run = gui.add_dropdown("Run shown", tuple(app.worker.run_names), initial_value="A")

        @run.on_update
        def _(ev):
            post("run", str(ev.target.value))

        inspect = {"view": view, "run": run}
        with gui.add_folder("Overlays"):
            for key, label in Overlays.LABELS.items():
                cb = gui.add_checkbox(label, getattr(Overlays(), key))

                @cb.on_update
                def _(ev, key=key):
                    post("overlays", key, bool(ev.target.value))

                inspect[f"ov_{key}"] = cb
        from linemark_studio.params_panel import make_params_panel

        inspect["params"] = make_params_panel(gui, app, "A", "Pipeline parameters (run A)", owner=session)
    with tabs.add_tab("Annotate"):
        ann = make_annotate_panel(gui, app.schema)
    with tabs.add_tab("Compare"):
        from linemark_studio.compare import make_compare_panel

        compare = make_compare_panel(gui, session)
    with tabs.add_tab("Profile"):
        from linemark_studio.profiler_panel import make_profiler_panel

        profiler = make_profiler_panel(gui, session)
    with tabs.add_tab("Sequence"):
        from linemark_studio.sequences_panel import make_sequences_panel

        sequences = make_sequences_panel(gui, session)

    @ann.tool.on_update
    def _(ev):
        post("tool", str(ev.target.value))

    @ann.cls.on_update
    def _(ev):
        post("class", app.schema.by_name(str(ev.target.value)).id)

    ann.finish.on_click(lambda ev: post("edit_cmd", "finish"))
    ann.delete.on_click(lambda ev: post("edit_cmd", "delete"))
    ann.undo_redo.on_click(lambda ev: post("edit_cmd", "undo" if ev.target.value == "Undo" else "redo"))
    ann.copy_prev.on_click(lambda ev: post("edit_cmd", "copy_prev"))
    ann.preannotate.on_click(lambda ev: post("edit_cmd", "preannotate"))
    ann.set_review.on_click(lambda ev: post("edit_cmd", "review", str(ann.review.value), str(ann.note.value)))
    ann.export.on_click(lambda ev: app.post_export(session, str(ann.export_dir.value)))
    ann.import_btn.on_click(lambda ev: app.post_import(session, str(ann.export_dir.value)))

    commands = []
    for label, key, mod, intent in HOTKEYS:
        c = gui.add_command(label, hotkey=key, modifier=mod)
        c.on_trigger(lambda ev, intent=intent: post(*intent))
        commands.append(c)
    for t in app.schema.line_types:
        c = gui.add_command(f"Class {t.hotkey}: {t.label}", hotkey=t.hotkey)
        c.on_trigger(lambda ev, tid=t.id: post("class", tid))
        commands.append(c)
    for i, tool in enumerate(TOOLS):
        c = gui.add_command(f"Tool: {tool}", hotkey="LVBXR"[i])
        c.on_trigger(lambda ev, tool=tool: (setattr(ann.tool, "value", tool), post("tool", tool)))
        commands.append(c)
    return Panels(session, tl, ann, inspect, compare, profiler, sequences, commands)

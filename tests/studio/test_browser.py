"""The studio in a real headless Chromium (issue 8, "Must show" 1). Screenshots go to the artefacts
folder (tests/studio/artifacts or $LINEMARK_TEST_ARTIFACTS)."""
from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest
from browser import Browser, bev_screen, drag, fisheye_screen, shot, wait_camera, wait_until

from linemark_studio.app import StudioApp
from linemark_studio.runner import StudioParams
from linemark_studio.source import SequenceSource

pytestmark = [pytest.mark.browser, pytest.mark.slow]

# The UI tests pin the ground-truth perception: they test the studio, not the network (and stay fast).
GT_RUNS = {"A": StudioParams(filtering=True, perception="gt"), "B": StudioParams(filtering=False, perception="gt")}


@pytest.fixture(scope="module")
def app(demo_or_tiny, tmp_path_factory):
    a = StudioApp(SequenceSource.open(demo_or_tiny), annotations_root=tmp_path_factory.mktemp("labels"),
                  roots=[demo_or_tiny], port=0, runs=GT_RUNS)
    a.worker.prefetch = False  # compute only what a test looks at: less CPU taken from the browser on CI
    yield a
    a.stop()


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.close()


def test_loads_on_demo_shows_panels_and_stepping_changes_bev(app, browser):
    page, s = browser.page(app)
    wait_until(lambda: app.worker.result("A", 0) is not None, 150, "pipeline result of frame 0")
    for text in ("Timeline", "Inspect", "Annotate", "Compare", "Profile", "Frame"):
        assert page.get_by_text(text, exact=True).first.is_visible(), text
    time.sleep(1.0)
    shot(page, "01_loaded")
    bev0 = s.drawer.last_bev.copy()
    page.keyboard.press("n")
    wait_until(lambda: s.state.frame == 1, 20, "frame 1 after the hotkey")
    wait_until(lambda: s.drawer.last_bev is not None and not np.array_equal(s.drawer.last_bev, bev0), 20, "new BEV")
    time.sleep(1.0)
    shot(page, "02_stepped")
    assert np.abs(s.drawer.last_bev.astype(int) - bev0.astype(int)).mean() > 0.5
    # the 3D scene of the same frame: ego car, lines and vehicles in metres
    page.get_by_role("tab", name="Inspect").click()
    _set_dropdown(page, "View", "3d")
    wait_camera(s, "3d")
    time.sleep(1.5)
    shot(page, "02b_scene3d")
    assert s.drawer.scene3d._vehicles or app.source.view(1).gt is None
    res = app.worker.result(s.state.run, 1)
    cars = np.asarray(res.cars_m if res.cars_m is not None else np.zeros((0, 2))).reshape(-1, 2)
    assert len(s.drawer.scene3d._detected) == int(np.all(np.isfinite(cars), axis=1).sum())
    _set_dropdown(page, "View", "board")
    wait_camera(s, "board")
    page.close()


def _set_dropdown(page, label: str, value: str) -> None:
    """Pick ``value`` in the viser dropdown labelled ``label`` (a Mantine select)."""
    box = page.get_by_label(label, exact=True).first
    box.click()
    page.get_by_role("option", name=value, exact=True).first.click()


def _labels_json(app, frame: int) -> dict:
    return json.loads(app.store.json_path(frame).read_text())


def _mask_png(app, frame: int) -> np.ndarray:
    return cv2.imread(str(app.store.mask_path(frame)), cv2.IMREAD_UNCHANGED)


def _click_polyline(page, s, app, frame: int, pts) -> None:
    """Click the BEV pixels ``pts`` with the line tool (each vertex waited for on disk), then Enter."""
    for uv in pts:
        k = len(app.store.get(frame).lines[0].points_px) if app.store.get(frame).lines else 0
        page.mouse.click(*bev_screen(page, s, uv))
        wait_until(lambda k=k: app.store.get(frame).lines and len(app.store.get(frame).lines[0].points_px) == k + 1,
                   20, "vertex saved")
    page.keyboard.press("Enter")
    wait_until(lambda: s.state.drawing is None, 10, "line finished")


def test_polyline_and_box_save_to_disk_undo_and_two_clients(app, browser):
    page, s = browser.page(app)
    page2, s2 = browser.page(app)
    frame = 2
    s.post("goto", frame)
    s2.post("goto", frame)
    wait_until(lambda: s.state.frame == frame and s2.state.frame == frame, 20, "both clients on frame 2")
    # --- polyline by clicks on the BEV (zoomed BEV view for precision)
    page.get_by_role("tab", name="Inspect").click()
    _set_dropdown(page, "View", "bev")
    wait_camera(s, "bev")
    pts = [(120.0, 150.0), (300.0, 150.0), (300.0, 400.0)]
    _click_polyline(page, s, app, frame, pts)
    time.sleep(0.8)
    shot(page, "03_polyline_drawn")
    d = _labels_json(app, frame)
    assert len(d["lines"]) == 1 and d["lines"][0]["type_id"] == 1
    got = np.array(d["lines"][0]["points_px"])
    assert np.abs(got - np.array(pts)).max() < 4.0, got  # clicks land within a few BEV pixels
    m = _mask_png(app, frame)
    assert m.shape == app.source.bev_spec.shape
    for u, v in [(210, 150), (300, 275)]:  # middles of the two segments: class 1 (parking), 5 px wide
        assert (m[v - 3:v + 4, u - 3:u + 4] == 1).any(), (u, v)
    assert m[500, 50] == 0 and m[150, 60] == 0
    # --- the second client sees the edit
    wait_until(lambda: s2.drawer.last_bev is not None and (np.abs(s2.drawer.last_bev[150, 150:270].astype(int)
               - app.source.view(frame).bev[150, 150:270].astype(int)).sum() > 0), 20, "client 2 redrew the line")
    time.sleep(0.8)
    shot(page2, "04_second_client_sees_line")
    # --- a vehicle box by dragging on the front fisheye view
    _set_dropdown(page, "View", "board")
    wait_camera(s, "board")
    page.get_by_role("tab", name="Annotate").click()
    _set_dropdown(page, "Tool", "box")
    wait_until(lambda: s.state.tool == "box", 10, "box tool")
    w, h = app.source.image_size
    a, b = (0.30 * w, 0.35 * h), (0.62 * w, 0.70 * h)
    drag(page, fisheye_screen(page, s, "front", a), fisheye_screen(page, s, "front", b))
    wait_until(lambda: app.store.get(frame).boxes, 20, "box saved")
    time.sleep(0.8)
    shot(page, "05_box_dragged")
    box = _labels_json(app, frame)["boxes"][0]
    assert box["camera"] == "front"
    assert np.abs(np.array(box["xyxy"]) - np.array([*a, *b])).max() < 0.03 * w, box
    wait_until(lambda: "front" in s2.drawer.last_fisheye and s2.app.store.get(frame).boxes, 10, "client 2 box")
    shot(page2, "06_second_client_sees_box")
    # --- undo removes them (box first, then the three vertices and the line)
    for _ in range(4):
        s.post("edit_cmd", "undo")
    page.keyboard.press("Control+z")
    wait_until(lambda: app.store.get(frame).is_empty, 20, "all undone")
    time.sleep(0.8)
    shot(page, "07_undone")
    d = _labels_json(app, frame)
    assert d["lines"] == [] and d["boxes"] == []
    assert _mask_png(app, frame).max() == 0
    page.close()
    page2.close()


def test_filtering_toggle_changes_shown_lines(app, browser):
    page, s = browser.page(app)
    page.get_by_role("tab", name="Inspect").click()
    _set_dropdown(page, "Perception", "gt-noisy")  # the noisy oracle: filtering has something to reject
    wait_until(lambda: app.worker.params("A").perception == "gt-noisy", 10, "noisy perception")
    n = len(app.source)
    app.worker.want("test", n - 1, "A")
    assert app.worker.wait_for("A", n - 1, timeout=300) is not None
    app.worker.forget("test")
    m = app.metrics("A")
    frame = int(np.nanargmax(m["rejected"]))
    assert m["rejected"][frame] >= 1
    s.post("goto", frame)
    wait_until(lambda: s.state.frame == frame and s.result() is not None, 60, "the frame with rejections")
    before = s.result().filtered_lines
    s.post("refresh", ["frame"])
    time.sleep(1.0)
    bev_before = s.drawer.last_bev.copy()
    shot(page, "08_filter_on_rejections")
    page.get_by_label("Filtering (Kalman backend)").first.click()
    wait_until(lambda: not app.worker.params("A").filtering, 10, "filtering off")
    wait_until(lambda: s.result() is not None and not np.array_equal(s.drawer.last_bev, bev_before), 300,
               "redrawn without filtering")
    after = s.result().filtered_lines
    time.sleep(0.8)
    shot(page, "09_filter_off")
    # filtering on shows the backend's tracks with rejected lines (red, crossed); off shows every raw fit
    assert (~before.accepted).sum() >= 1 and after.accepted.all()
    assert (before.track_id >= 0).any() and (after.track_id < 0).all()
    page.get_by_label("Filtering (Kalman backend)").first.click()
    wait_until(lambda: app.worker.params("A").filtering, 10, "filtering back on")
    _set_dropdown(page, "Perception", "gt")
    wait_until(lambda: app.worker.params("A").perception == "gt", 10, "gt perception again")
    page.close()


def test_compare_rerun_viewer_and_profiler(app, browser):
    import urllib.request

    from linemark_studio.rerun_viewer import read_curves

    page, s = browser.page(app)
    n = len(app.source)
    s.post("goto", 8)
    page.get_by_role("tab", name="Inspect").click()
    _set_dropdown(page, "View", "compare")
    wait_camera(s, "compare")
    wait_until(lambda: app.worker.result("B", 8) is not None, 150, "run B at frame 8")
    s.post("refresh", ["frame"])
    time.sleep(1.0)
    shot(page, "10_compare_side_by_side")
    assert s.drawer.handles["bev_b"].visible
    page.get_by_role("tab", name="Compare").click()
    for run in ("A", "B"):  # the button finishes both runs itself; waiting here keeps its own wait short
        app.worker.want("test", n - 1)
        assert app.worker.wait_for(run, n - 1, timeout=300) is not None
    app.worker.forget("test")
    page.get_by_role("button", name="Open Rerun viewer (sigma, dC0/dC1 of A and B)").click()
    wait_until(lambda: app.rerun_url is not None, 150, "the Rerun viewer")
    html = urllib.request.urlopen(app.rerun_url.split("?")[0], timeout=10).read().decode()
    assert "Rerun" in html
    curves = read_curves(app.rerun_path)
    for run in ("A", "B"):
        for key in ("sigma", "dC0", "dC1"):
            assert len(curves.get(f"/curves/{key}/{run}", {})) >= n // 2, (key, run, sorted(curves))
    time.sleep(1.0)
    shot(page, "11_compare_curves_rerun")
    page.get_by_role("tab", name="Profile").click()
    s.post("refresh", ["gui"])
    time.sleep(1.0)
    shot(page, "12_profiler")
    assert page.get_by_text("median ms").first.is_visible()
    # the simulated 820A table of the shipped profile (linemark/models/profile_820a.json), by default
    md = s.panels.profiler.simulated.content
    assert "SIMULATED" in md and "| **total** |" in md and "fits 60 ms" in md and "profile_820a.json" in md
    assert page.get_by_text("fits 60 ms").first.is_visible()
    page.get_by_text("fits 60 ms").first.scroll_into_view_if_needed()
    time.sleep(0.5)
    shot(page, "12b_profiler_simulated")
    page.close()


def test_vertex_drag_brush_and_eraser(app, browser):
    page, s = browser.page(app)
    frame = 10
    s.post("goto", frame)
    page.get_by_role("tab", name="Inspect").click()
    _set_dropdown(page, "View", "bev")
    wait_camera(s, "bev")
    wait_until(lambda: s.state.frame == frame, 10, "frame 10")
    _click_polyline(page, s, app, frame, [(100.0, 200.0), (300.0, 200.0)])
    page.keyboard.press("v")  # edit tool
    wait_until(lambda: s.state.tool == "edit", 10, "edit tool by hotkey")
    drag(page, bev_screen(page, s, (300.0, 200.0)), bev_screen(page, s, (300.0, 330.0)))
    wait_until(lambda: abs(app.store.get(frame).lines[0].points_px[1][1] - 330.0) < 4.0, 20, "vertex moved")
    m = _mask_png(app, frame)
    assert (m[262:268, 196:205] == 1).any() and m[200, 290] == 0  # the segment now runs to (300, 330)
    page.keyboard.press("2")
    page.keyboard.press("b")  # brush, class 2 (lane)
    wait_until(lambda: s.state.tool == "brush" and s.state.type_id == 2, 10, "brush + lane by hotkeys")
    drag(page, bev_screen(page, s, (100.0, 480.0)), bev_screen(page, s, (220.0, 480.0)))
    wait_until(lambda: app.store.get(frame).strokes, 20, "brush stroke saved")
    assert (_mask_png(app, frame)[476:485, 150:170] == 2).any()
    page.keyboard.press("x")  # eraser across the painted stroke
    wait_until(lambda: s.state.tool == "eraser", 10, "eraser")
    drag(page, bev_screen(page, s, (160.0, 440.0)), bev_screen(page, s, (160.0, 520.0)))
    wait_until(lambda: len(app.store.get(frame).strokes) == 2, 20, "eraser stroke saved")
    m = _mask_png(app, frame)
    assert (m[478:483, 157:164] == 0).all() and (m[476:485, 110:130] == 2).any()
    time.sleep(0.8)
    shot(page, "13_edit_brush_eraser")
    page.close()


def test_two_clients_conflict_is_detected_not_overwritten(app, browser):
    page, s = browser.page(app)
    page2, s2 = browser.page(app)
    frame = 20
    for sess in (s, s2):
        sess.post("goto", frame)
    wait_until(lambda: s.state.frame == frame and s2.state.frame == frame, 20, "both on frame 20")
    for sess in (s, s2):
        wait_camera(sess, "board")
    page.keyboard.press("r")  # box tool on client 1
    wait_until(lambda: s.state.tool == "box", 10, "box tool")
    w, h = app.source.image_size
    drag(page, fisheye_screen(page, s, "rear", (0.2 * w, 0.3 * h)), fisheye_screen(page, s, "rear", (0.5 * w, 0.6 * h)))
    wait_until(lambda: app.store.get(frame).boxes, 20, "client 1's box")
    x0 = app.store.get(frame).boxes[0].xyxy[0]
    page2.keyboard.press("v")  # client 2 moves that box with the edit tool
    wait_until(lambda: s2.state.tool == "edit", 10, "edit tool on client 2")
    drag(page2, fisheye_screen(page2, s2, "rear", (0.35 * w, 0.45 * h)), fisheye_screen(page2, s2, "rear", (0.45 * w, 0.45 * h)))
    wait_until(lambda: app.store.get(frame).boxes[0].xyxy[0] > x0 + 0.05 * w, 20, "client 2 moved the box")
    moved = _labels_json(app, frame)
    page.keyboard.press("Control+z")  # client 1's undo would delete client 2's work: refused and said
    wait_until(lambda: s.last_error and "changed since" in s.last_error, 20, "conflict reported to client 1")
    assert _labels_json(app, frame) == moved
    wait_until(lambda: page.get_by_text("Conflict").first.is_visible(), 10, "conflict toast on client 1")
    shot(page, "14_conflict_client1")
    shot(page2, "15_conflict_client2_moved_box")
    page.close()
    page2.close()


def test_annotate_buttons_review_progress_jumps_and_overlays(app, browser):
    """The Annotate panel's buttons (pre-annotate, copy previous, delete, review, export), redo, the
    progress view, the timeline's jump by ground-truth error and an overlay toggle, all through the UI."""
    page, s = browser.page(app)
    n = len(app.source)
    f0 = 5
    app.worker.want("test", n - 1)
    for run in ("A", "B"):
        assert app.worker.wait_for(run, n - 1, timeout=300) is not None
    s.post("goto", f0)
    wait_until(lambda: s.state.frame == f0, 20, f"frame {f0}")
    page.get_by_role("tab", name="Annotate").click()
    # --- pre-annotate from the pipeline: its accepted lines and confident boxes become labels
    page.get_by_role("button", name="Pre-annotate from pipeline").click()
    wait_until(lambda: app.store.get(f0).lines, 20, "pre-annotated lines")
    res = app.worker.result("A", f0)
    assert len(app.store.get(f0).lines) == int(res.filtered_lines.accepted.sum())
    assert _mask_png(app, f0).max() > 0
    # copying from an empty previous frame changes nothing (it would only wipe this frame)
    rev = app.store.get(f0).revision
    page.get_by_role("button", name="Copy labels from previous frame").click()
    wait_until(lambda: page.get_by_text("has no labels: nothing copied").first.is_visible(), 10, "the notice")
    assert app.store.get(f0).revision == rev and app.store.get(f0).lines
    # --- next frame (hotkey), copy the previous frame's labels
    page.keyboard.press("n")
    wait_until(lambda: s.state.frame == f0 + 1, 20, "next frame")
    page.get_by_role("button", name="Copy labels from previous frame").click()
    wait_until(lambda: app.store.get(f0 + 1).lines, 20, "copied labels")
    pts = lambda f: [ln.points_px for ln in app.store.get(f).lines]  # noqa: E731
    assert pts(f0 + 1) == pts(f0)
    # --- undo (Ctrl+Z) and redo (Ctrl+Y) of the copy
    page.keyboard.press("Control+z")
    wait_until(lambda: app.store.get(f0 + 1).is_empty, 20, "copy undone")
    page.keyboard.press("Control+y")
    wait_until(lambda: pts(f0 + 1) == pts(f0), 20, "copy redone")
    page.keyboard.press("Control+z")
    wait_until(lambda: app.store.get(f0 + 1).is_empty, 20, "copy undone again")
    page.keyboard.press("Control+Shift+z")  # the other redo key
    wait_until(lambda: pts(f0 + 1) == pts(f0), 20, "copy redone by Ctrl+Shift+Z")
    # --- delete a box: select it in the edit tool by clicking inside it on its fisheye view
    boxes = app.store.get(f0 + 1).boxes
    if boxes:
        b = max(boxes, key=lambda x: (x.xyxy[2] - x.xyxy[0]) * (x.xyxy[3] - x.xyxy[1]))  # the easiest to hit
        _set_dropdown(page, "Tool", "edit")
        wait_until(lambda: s.state.tool == "edit", 10, "edit tool")
        x0, y0, x1, y1 = b.xyxy
        page.mouse.click(*fisheye_screen(page, s, b.camera, ((x0 + x1) / 2, (y0 + y1) / 2)))
        wait_until(lambda: s.state.sel_box is not None, 10, "box selected")
        sel = s.state.sel_box
        page.get_by_role("button", name="Delete selected (Del)").click()
        wait_until(lambda: sel not in {x.id for x in app.store.get(f0 + 1).boxes}, 10, "box deleted")
        assert sel not in {x["id"] for x in _labels_json(app, f0 + 1)["boxes"]}
    # --- review state with a note; the progress view counts it
    _set_dropdown(page, "State", "rejected")
    # viser's text inputs are not linked to their label (no id): the input in the label's row
    note = page.locator("xpath=//label[normalize-space()='Note']/ancestor::*[.//input][1]//input").first
    note.fill("paint worn at the slot ends")
    note.press("Enter")
    wait_until(lambda: s.panels.annotate.note.value == "paint worn at the slot ends", 10, "note typed")
    page.get_by_role("button", name="Set review state").click()
    wait_until(lambda: app.store.get(f0 + 1).review == "rejected", 10, "review saved")
    d = _labels_json(app, f0 + 1)
    assert d["review"] == {"state": "rejected", "note": "paint worn at the slot ends"}
    prog = app.store.progress()
    assert prog.rejected >= 1 and prog.labelled >= 2
    wait_until(lambda: f"rejected {prog.rejected}" in s.panels.annotate.progress.content, 10, "progress view")
    time.sleep(0.8)
    shot(page, "17_review_and_progress")
    # --- export through the button: masks, COCO, polylines on disk
    page.get_by_text("Export / import").first.click()
    page.get_by_role("button", name="Export masks + COCO + polylines").click()
    out = app.annotations_root / "exports"
    wait_until(lambda: (out / "masks" / f"{f0:06d}.png").is_file() and any(out.glob("*.json")), 30, "export files")
    # --- jump to the worst frame by ground-truth error
    page.get_by_role("tab", name="Inspect").click()
    _set_dropdown(page, "Jump by", "GT error")
    from linemark_studio.timeline import frame_scores, worst_frame

    m = app.metrics("A")
    want = worst_frame(frame_scores("GT error", m["sigma"], m["gt_error"], m["rejected"]))
    page.get_by_role("button", name="Worst").click()
    wait_until(lambda: s.state.frame == want, 20, f"worst frame {want} by GT error")
    # --- an overlay toggle: the segmentation mask off changes the BEV, on restores it
    wait_until(lambda: s.drawer.last_bev is not None, 10, "BEV drawn")
    time.sleep(0.5)
    before = s.drawer.last_bev.copy()
    page.get_by_label("Segmentation mask", exact=True).first.click()
    wait_until(lambda: not s.state.overlays.mask, 10, "mask overlay off")
    wait_until(lambda: not np.array_equal(s.drawer.last_bev, before), 10, "BEV without the mask")
    time.sleep(0.8)
    shot(page, "18_mask_overlay_off")
    page.get_by_label("Segmentation mask", exact=True).first.click()
    wait_until(lambda: s.state.overlays.mask and np.array_equal(s.drawer.last_bev, before), 10, "mask overlay on")
    app.worker.forget("test")
    page.close()


def test_vertex_insert_delete_box_resize_import_and_play_hotkey(app, browser):
    """The edit paths not covered above, all through the UI: shift+click inserts a vertex on the selected
    line, Delete removes the selected vertex and then the whole line; a box corner dragged resizes the box
    (the opposite corner stays); Export, Delete, Import brings the box back as exported; space plays and
    pauses."""
    page, s = browser.page(app)
    frame = 30
    s.post("goto", frame)
    wait_until(lambda: s.state.frame == frame, 20, f"frame {frame}")
    page.get_by_role("tab", name="Inspect").click()
    _set_dropdown(page, "View", "bev")
    wait_camera(s, "bev")
    page.keyboard.press("l")  # line tool
    wait_until(lambda: s.state.tool == "line", 10, "line tool")
    _click_polyline(page, s, app, frame, [(100.0, 300.0), (300.0, 300.0)])
    lid = app.store.get(frame).lines[0].id
    # --- edit tool: a click on the segment (away from its vertices) selects the line
    page.keyboard.press("v")
    wait_until(lambda: s.state.tool == "edit", 10, "edit tool")
    page.mouse.click(*bev_screen(page, s, (200.0, 300.0)))
    wait_until(lambda: s.state.sel_line == lid and s.state.sel_vertex is None, 10, "line selected")
    # --- shift+click inserts a vertex between the two
    page.keyboard.down("Shift")
    page.mouse.click(*bev_screen(page, s, (200.0, 340.0)))
    page.keyboard.up("Shift")
    wait_until(lambda: len(app.store.get(frame).line(lid).points_px) == 3, 20, "vertex inserted by shift+click")
    pts = np.array(_labels_json(app, frame)["lines"][0]["points_px"])
    assert np.abs(pts[1] - (200.0, 340.0)).max() < 4.0 and np.abs(pts[[0, 2]] - [(100, 300), (300, 300)]).max() < 4.0
    assert (_mask_png(app, frame)[316:324, 146:154] == 1).any()   # the mask follows the bent line
    time.sleep(0.8)
    shot(page, "19_vertex_inserted")
    # --- Delete removes the selected (inserted) vertex, then the whole line once it is selected
    assert s.state.sel_vertex == 1
    page.keyboard.press("Delete")
    wait_until(lambda: len(app.store.get(frame).line(lid).points_px) == 2, 20, "vertex deleted")
    assert np.abs(np.array(_labels_json(app, frame)["lines"][0]["points_px"]) - [(100, 300), (300, 300)]).max() < 4.0
    page.mouse.click(*bev_screen(page, s, (200.0, 300.0)))
    wait_until(lambda: s.state.sel_line == lid and s.state.sel_vertex is None, 10, "line selected again")
    page.keyboard.press("Delete")
    wait_until(lambda: not app.store.get(frame).lines, 20, "line deleted")
    assert _labels_json(app, frame)["lines"] == [] and _mask_png(app, frame).max() == 0
    # --- a box on the right view, then its bottom-right corner dragged outwards: a resize
    _set_dropdown(page, "View", "board")
    wait_camera(s, "board")
    page.evaluate("document.activeElement && document.activeElement.blur()")  # hotkeys, not the dropdown's input
    page.keyboard.press("r")
    wait_until(lambda: s.state.tool == "box", 10, "box tool")
    w, h = app.source.image_size
    a, b = (0.30 * w, 0.30 * h), (0.55 * w, 0.60 * h)
    drag(page, fisheye_screen(page, s, "right", a), fisheye_screen(page, s, "right", b))
    wait_until(lambda: app.store.get(frame).boxes, 20, "box saved")
    before = app.store.get(frame).boxes[0].xyxy
    page.keyboard.press("v")
    wait_until(lambda: s.state.tool == "edit", 10, "edit tool")
    c = (before[2] - 0.01 * w, before[3] - 0.01 * h)            # just inside the corner
    drag(page, fisheye_screen(page, s, "right", c), fisheye_screen(page, s, "right", (c[0] + 0.12 * w, c[1] + 0.10 * h)))
    wait_until(lambda: app.store.get(frame).boxes[0].xyxy[2] > before[2] + 0.08 * w, 20, "box resized")
    after = _labels_json(app, frame)["boxes"][0]["xyxy"]
    assert abs(after[0] - before[0]) < 1.0 and abs(after[1] - before[1]) < 1.0      # the other corner stays
    assert abs(after[2] - (before[2] + 0.12 * w)) < 0.03 * w and abs(after[3] - (before[3] + 0.10 * h)) < 0.03 * h
    time.sleep(0.8)
    shot(page, "20_box_resized")
    # --- export, delete the box, import: the box is back as exported
    page.get_by_role("tab", name="Annotate").click()
    page.get_by_text("Export / import").first.click()
    folder = page.locator("xpath=//label[normalize-space()='Folder']/ancestor::*[.//input][1]//input").first
    folder.fill("exports_roundtrip")
    folder.press("Enter")
    wait_until(lambda: s.panels.annotate.export_dir.value == "exports_roundtrip", 10, "export folder typed")
    page.get_by_role("button", name="Export masks + COCO + polylines").click()
    out = app.annotations_root / "exports_roundtrip"
    wait_until(lambda: (out / "masks" / f"{frame:06d}.png").is_file(), 30, "export files")
    time.sleep(1.0)  # the export task writes its last file and reports
    page.mouse.click(*fisheye_screen(page, s, "right", ((after[0] + after[2]) / 2, (after[1] + after[3]) / 2)))
    wait_until(lambda: s.state.sel_box is not None, 10, "box selected")
    page.keyboard.press("Delete")
    wait_until(lambda: not app.store.get(frame).boxes, 20, "box deleted")
    page.get_by_role("button", name="Import polylines + COCO").click()
    wait_until(lambda: app.store.get(frame).boxes, 30, "box imported")
    got = _labels_json(app, frame)["boxes"][0]
    assert got["camera"] == "right" and np.abs(np.array(got["xyxy"]) - np.array(after)).max() < 0.01
    time.sleep(0.8)
    shot(page, "21_box_imported")
    # --- space plays (frames advance on their own) and pauses
    page.get_by_role("tab", name="Inspect").click()
    f_start = s.state.frame
    page.evaluate("document.activeElement && document.activeElement.blur()")  # not a focused tab or input
    page.keyboard.press("Space")
    wait_until(lambda: s.state.playing and s.state.frame >= f_start + 2, 60, "playing by the space hotkey")
    wait_until(lambda: "frames/s of 10 asked" in s.panels.timeline.status.content, 20, "the achieved rate shown")
    page.keyboard.press("Space")
    wait_until(lambda: not s.state.playing, 10, "paused by the space hotkey")
    f_paused = s.state.frame
    time.sleep(1.0)
    assert s.state.frame == f_paused
    page.keyboard.press("PageUp")
    wait_until(lambda: s.state.frame == f_paused - 1, 10, "previous frame by PageUp")
    page.keyboard.press("PageDown")
    wait_until(lambda: s.state.frame == f_paused, 10, "next frame by PageDown")
    page.close()

"""Opening another sequence from the UI (Sequence tab), in a real headless Chromium: only folders under
the roots given on the command line; a path with '..' or outside them is refused with a message and the
open sequence stays (issue 8, "Start" and "Bad input")."""
from __future__ import annotations

import shutil
import time

import numpy as np
import pytest
from browser import Browser, shot, wait_until

from linemark_studio.app import StudioApp
from linemark_studio.runner import StudioParams
from linemark_studio.source import SequenceSource

pytestmark = [pytest.mark.browser, pytest.mark.slow]

GT_RUNS = {"A": StudioParams(filtering=True, perception="gt"), "B": StudioParams(filtering=False, perception="gt")}


def _open(page, path: str) -> None:
    box = page.locator("xpath=//label[normalize-space()='Path']/ancestor::*[.//input][1]//input").first
    box.fill(path)
    box.press("Enter")
    page.get_by_role("button", name="Open sequence").click()


def test_open_sequence_from_the_ui_only_under_the_roots(demo_or_tiny, tiny_sequence, tmp_path):
    root = tmp_path / "roots"
    shutil.copytree(tiny_sequence, root / "parking_b")  # a real folder under the root (symlinks are resolved)
    start = SequenceSource.open(demo_or_tiny)
    app = StudioApp(start, annotations_root=tmp_path / "labels", roots=[root], port=0, runs=GT_RUNS)
    app.worker.prefetch = False
    b = Browser()
    try:
        page, s = b.page(app)
        page.get_by_role("tab", name="Sequence").click()
        assert str(root / "parking_b") in s.panels.sequences.choice.options   # found under the root
        n0, bev0 = len(app.source), s.drawer.last_bev.copy()
        # --- refused: '..' and a folder outside the roots; the open sequence stays
        _open(page, "parking_b/../parking_b")
        wait_until(lambda: page.get_by_text("must not contain '..'").first.is_visible(), 20, "the '..' message")
        _open(page, str(tiny_sequence))
        wait_until(lambda: page.get_by_text("outside the allowed sequence roots").first.is_visible(), 20,
                   "the outside-the-roots message")
        assert app.source is start and len(app.source) == n0
        assert any("outside the allowed sequence roots" in m for m in app.messages)   # also in the log's list
        time.sleep(0.8)
        shot(page, "22_open_refused")
        # --- allowed: a folder under the root, by its path relative to it
        _open(page, "parking_b")
        wait_until(lambda: app.source is not start and len(app.source) == 12, 60, "the sequence opened")
        wait_until(lambda: s.state.frame == 0 and s.drawer.last_bev is not None
                   and s.drawer.last_bev.shape == bev0.shape and not np.array_equal(s.drawer.last_bev, bev0),
                   60, "the new sequence's BEV drawn")
        wait_until(lambda: "(12 frames)" in s.panels.sequences.info.content, 20, "the Sequence tab says so")
        assert s.panels.timeline.slider.max == 11
        time.sleep(0.8)
        shot(page, "23_sequence_opened")
        page.close()
    finally:
        b.close()
        app.stop()

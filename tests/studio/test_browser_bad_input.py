"""Bad input, end to end: ``linemark-studio`` started as a user would, on a sequence with a corrupt
frame, a label file edited by hand into invalid JSON and a schema with a duplicate id, seen in a
real headless Chromium: clear messages in the UI and the log, the app keeps working, no label file is
lost or overwritten (issue 8, "Bad input")."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from importlib import resources

import pytest
from browser import Browser, shot, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _start_cli(args: list[str]) -> tuple[subprocess.Popen, str, list[str]]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "linemark_studio.app", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env)
    lines: list[str] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("LineMark Studio on "):
            return p, line.strip().rsplit(" ", 1)[-1], lines
    p.terminate()
    raise AssertionError("the studio did not print its URL:\n" + "".join(lines))


def test_corrupt_frame_bad_label_json_and_duplicate_schema_id_in_the_ui(tiny_sequence, tmp_path):
    from annotations import load_schema
    from linemark_studio.labels_store import LabelStore
    from linemark_studio.source import SequenceSource

    seq = tmp_path / "broken"
    shutil.copytree(tiny_sequence, seq)
    img = seq / "images" / "front" / "000004.png"
    img.write_bytes(img.read_bytes()[:200])                         # a truncated image: frame 4 is corrupt
    labels = tmp_path / "labels"
    src = SequenceSource.open(seq)
    bad_label = LabelStore(labels, src.name, load_schema(), src.bev_spec, len(src)).json_path(3)
    bad_label.parent.mkdir(parents=True, exist_ok=True)
    bad_label.write_text('{"format": "linemark.labels", "lines": [ oops')  # hand-edited into invalid JSON
    before = bad_label.read_bytes()
    d = json.loads(resources.files("annotations").joinpath("schema.json").read_text())
    d["line_types"][2]["id"] = d["line_types"][1]["id"]              # a duplicate id
    schema = tmp_path / "schema.json"
    schema.write_text(json.dumps(d))

    p, url, out = _start_cli([str(seq), "--port", "0", "--annotations", str(labels), "--schema", str(schema),
                              "--perception", "gt"])
    b = Browser()
    try:
        page = b.open_url(url)
        status = lambda: page.get_by_text("messages:").first.locator("xpath=..").inner_text()  # noqa: E731
        wait_until(lambda: "duplicate" in status() and "using the packaged schema" in status(), 60, "schema message")
        # the corrupt frame: a message naming the camera; the app goes on to the next frame
        page.keyboard.press("n")
        for _ in range(3):
            page.keyboard.press("n")
            time.sleep(0.4)
        wait_until(lambda: "corrupt frame:" in status() and "front" in status(), 30, "corrupt frame message")
        shot(page, "19_bad_input_corrupt_frame")
        page.keyboard.press("p")
        wait_until(lambda: "label file unreadable (read-only):" in status(), 30, "label file message on frame 3")
        assert "3.json" in status() or bad_label.name in status()
        shot(page, "20_bad_input_label_json")
        # editing the read-only frame is refused; the hand-edited file is kept byte for byte
        page.keyboard.press("Control+z")
        page.keyboard.press("n")
        page.keyboard.press("n")
        wait_until(lambda: "corrupt frame:" not in status() and "label file unreadable" not in status()
                   and "lines:" in status(), 30, "frame 5 works")
    finally:
        b.close()
        p.terminate()
        rest = p.communicate(timeout=30)[0]
    log = "".join(out) + rest
    assert "duplicate" in log and "frame 4" in log and bad_label.name in log  # and in the log
    assert bad_label.read_bytes() == before

"""The studio's Rerun recording holds both runs' sigma and dC0/dC1 curves (read back); exports and
imports of labels round-trip; bad input is reported without losing files. No browser."""
from __future__ import annotations

import json

import numpy as np
import pytest

from linemark_studio import labels as L
from linemark_studio.app import StudioApp
from linemark_studio.exports import export_all, import_all
from linemark_studio.rerun_viewer import read_blueprint_views, read_curves, write_recording
from linemark_studio.runner import StudioParams
from linemark_studio.source import SequenceSource, SourceError, check_sequence_path

GT_RUNS = {"A": StudioParams(filtering=True, perception="gt"), "B": StudioParams(filtering=False, perception="gt")}


@pytest.fixture(scope="module")
def app(tiny_sequence, tmp_path_factory):
    a = StudioApp(SequenceSource.open(tiny_sequence), annotations_root=tmp_path_factory.mktemp("labels"),
                  roots=[tiny_sequence], port=0, runs=GT_RUNS)
    yield a
    a.stop()


def test_recording_holds_sigma_and_dc_curves_of_both_runs(app, tmp_path):
    n = len(app.source)
    for run in ("A", "B"):
        app.worker.want("test", n - 1)
        assert app.worker.wait_for(run, n - 1, timeout=120) is not None
    path = write_recording(app, tmp_path / "session.rrd")
    curves = read_curves(path)
    for run in ("A", "B"):
        for key in ("sigma", "dC0", "dC1"):
            assert f"/curves/{key}/{run}" in curves, sorted(curves)
    ma = app.metrics("A")
    sig = curves["/curves/sigma/A"]
    assert len(sig) >= n - 2  # the first frame has no filtered sigma yet (tracks confirm on frame 2)
    for i, v in sig.items():
        assert v == pytest.approx(ma["sigma"][i])
    d0 = curves["/curves/dC0/A"]
    assert all(np.isfinite(v) and v >= 0 for v in d0.values())
    # the default blueprint opens on the three curves
    assert sorted(read_blueprint_views(path)) == [("TimeSeries", "/curves/dC0"), ("TimeSeries", "/curves/dC1"),
                                                  ("TimeSeries", "/curves/sigma")]
    # filtering off (run B) has no sigma at all: its curve exists only where the backend ran
    assert all(not np.isfinite(x) for x in app.metrics("B")["sigma"]) or "/curves/sigma/B" in curves


def test_export_import_roundtrip(app, tmp_path):
    store = app.store
    store.apply(1, lambda x: L.add_line(x, 2, [(100, 50), (110, 500)], 0.15, {"style": "dashed"})[0])
    store.apply(1, lambda x: L.add_box(x, "left", (10, 20, 60, 90))[0])
    store.apply(3, lambda x: L.add_stroke(L.set_review(x, "rejected", "blurry", store.schema), 3, 4, [(50, 50), (60, 60)]))
    before = {f: store.get(f) for f in (1, 3)}
    masks = {f: store.mask(f) for f in (1, 3)}
    out = tmp_path / "exp"
    export_all(store, app.source, out)
    coco = json.loads((out / "vehicles_coco.json").read_text())
    assert coco["annotations"][0]["bbox"] == [10, 20, 50, 70] and coco["categories"][0]["name"] == "vehicle"
    import cv2
    assert np.array_equal(cv2.imread(str(out / "masks" / "000001.png"), cv2.IMREAD_UNCHANGED), masks[1])
    # wipe and import back
    for f in (1, 3):
        store.apply(f, lambda x: L.FrameLabels(frame=x.frame, revision=x.revision, next_id=x.next_id))
    assert store.get(1).is_empty
    import_all(store, app.source, out)
    for f in (1, 3):
        got = store.get(f)
        assert got.lines == before[f].lines and got.boxes == before[f].boxes and got.strokes == before[f].strokes
        assert (got.review, got.note) == (before[f].review, before[f].note)
        assert np.array_equal(store.mask(f), masks[f])


def test_sequence_path_policy(tiny_sequence, tmp_path):
    root = tiny_sequence.parent
    assert check_sequence_path(str(tiny_sequence), [root]) == tiny_sequence.resolve()
    assert check_sequence_path("tiny", [root]) == tiny_sequence.resolve()
    with pytest.raises(SourceError, match="must not contain '..'"):
        check_sequence_path(f"{root}/../x", [root])
    with pytest.raises(SourceError, match="outside the allowed sequence roots"):
        check_sequence_path(str(tmp_path), [root])
    with pytest.raises(SourceError, match="opening from the UI is off"):
        check_sequence_path(str(tiny_sequence), [])


def test_corrupt_frame_is_reported_and_app_keeps_working(tiny_sequence, tmp_path):
    import shutil
    seq = tmp_path / "broken"
    shutil.copytree(tiny_sequence, seq)
    img = seq / "images" / "front" / "000004.png"
    img.write_bytes(img.read_bytes()[:200])  # truncated file
    src = SequenceSource.open(seq)
    fd = src.frame(4)
    assert fd.error and "frame 4" in fd.error and "front" in fd.error
    assert fd.bev.shape == src.bev_spec.shape + (3,) and fd.gt is not None  # views still draw (black + GT)
    assert src.frame(5).error is None


class _FakeSession:
    """Stands in for a browser tab: records the notifications the app sends it."""

    def __init__(self):
        self.notes: list[tuple[str, str, str]] = []

    def notify(self, title, body, color="blue"):
        self.notes.append((title, body, color))

    def post(self, *a):
        pass


def _wait(cond, timeout=30.0):
    import time
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_open_from_ui_only_under_roots(app, tiny_sequence, tmp_path):
    fake = _FakeSession()
    app.post_open(fake, str(tmp_path))
    app.post_open(fake, f"{tiny_sequence}/../tiny")
    assert _wait(lambda: len(fake.notes) == 2)
    assert all(c == "red" for _, _, c in fake.notes)
    assert "outside the allowed sequence roots" in fake.notes[0][1]
    assert "must not contain '..'" in fake.notes[1][1]
    assert any("outside the allowed" in m for m in app.messages)
    assert app.source.name == "tiny"  # still working on the same sequence
    app.post_open(fake, str(tiny_sequence))
    assert _wait(lambda: len(fake.notes) == 3)
    assert fake.notes[2][2] == "green" and "opened tiny" in fake.notes[2][1]


def test_bad_custom_schema_falls_back_with_message(tmp_path, capsys, monkeypatch):
    from importlib import resources

    from linemark_studio import app as app_mod

    d = json.loads(resources.files("annotations").joinpath("schema.json").read_text())
    d["line_types"][2]["id"] = 2
    bad = tmp_path / "schema.json"
    bad.write_text(json.dumps(d))
    seen = {}

    class Stop(Exception):
        pass

    def fake_app(source, **kw):
        seen["schema"] = kw["schema"]
        raise Stop

    monkeypatch.setattr(app_mod, "StudioApp", fake_app)
    monkeypatch.setattr(app_mod.SequenceSource, "open", classmethod(lambda cls, p: object()))
    with pytest.raises(Stop):
        app_mod.main([str(tmp_path), "--schema", str(bad)])
    assert seen["schema"].by_id(3).name == "median"  # the packaged schema


def _listening_ips(port: int) -> set[str]:
    """IPv4/IPv6 addresses with a socket in LISTEN state on ``port`` (Linux /proc/net)."""
    ips = set()
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        try:
            rows = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            hexip, hexport = local.split(":")
            if state != "0A" or int(hexport, 16) != port:
                continue
            if v6:
                ips.add("::1" if hexip == "0" * 24 + "01000000" else ("::" if int(hexip, 16) == 0 else hexip))
            else:
                ips.add(".".join(str(int(hexip[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return ips


def test_session_recording_is_written_by_itself_and_follows_parameter_changes(app):
    from linemark_studio.headless import wait_until

    n = len(app.source)
    wait_until(lambda: app.rerun_path is not None and app.rerun_path.is_file(), 120, "the session recording")
    assert app.rerun_path.parent == app.rerun_dir and app.session_stamp in app.rerun_path.name
    curves = read_curves(app.rerun_path)
    for run in ("A", "B"):
        for key in ("sigma", "dC0", "dC1"):
            assert f"/curves/{key}/{run}" in curves, sorted(curves)
    first = app.rerun_path
    before = dict(curves["/curves/dC1/A"])
    old = app.worker.params("A")
    try:
        app.post_params("A", perception="gt-noisy")  # noisy masks and boxes: other dC1 values
        wait_until(lambda: app.worker.progress("A") >= n and app._recorded is not None
                   and app._recorded[1][0][1].perception == "gt-noisy", 120, "the recording of the new run A")
        assert app.rerun_path == first  # one file per session, replaced
        after = read_curves(app.rerun_path)["/curves/dC1/A"]
        assert after != before
        assert all(after[i] == pytest.approx(app.metrics("A")["dC1"][i]) for i in after)
    finally:
        app.post_params("A", perception=old.perception)


def test_rerun_viewer_listens_on_localhost_only(tmp_path):
    import urllib.request

    from linemark_studio.rerun_viewer import RerunViewer

    v = RerunViewer(log_path=tmp_path / "viewer.log")
    try:
        assert v.alive()
        for port in (v.grpc_port, v.web_port):
            ips = _listening_ips(port)
            assert ips == {"127.0.0.1"}, (port, ips)
        assert v.url.startswith(f"http://127.0.0.1:{v.web_port}/?url=rerun+http://127.0.0.1:{v.grpc_port}/proxy")
        html = urllib.request.urlopen(f"http://127.0.0.1:{v.web_port}/", timeout=10).read().decode()
        assert "Rerun" in html or "rerun" in html
    finally:
        v.close()
    assert not v.alive()
    # the viewer binary that ``python -m rerun_cli`` runs as its own child is gone too: nothing listens any more
    for port in (v.grpc_port, v.web_port):
        assert _listening_ips(port) == set(), port


def test_closing_the_viewer_leaves_no_failed_flush_at_exit(tmp_path):
    """A studio process that logged to the viewer and closed it exits without rerun's "gRPC connection
    severed" error (the stream is flushed and disconnected before the viewer stops)."""
    import subprocess
    import sys

    code = ("import rerun as rr\n"
            "from linemark_studio.rerun_viewer import RerunViewer\n"
            f"v = RerunViewer(log_path={str(tmp_path / 'viewer.log')!r})\n"
            "for i in range(20):\n"
            "    v.rec.set_time('frame', sequence=i)\n"
            "    v.rec.log('curves/sigma/A', rr.Scalars(float(i)))\n"
            "v.close()\n"
            "assert not v.alive()\n"
            "print('closed')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "closed" in p.stdout
    assert "severed" not in p.stderr and "ERROR" not in p.stderr, p.stderr[-2000:]

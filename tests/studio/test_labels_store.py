"""Label model, store (autosave, revisions, conflicts, bad files) and undo/redo — no browser."""
from __future__ import annotations

import json

import numpy as np
import pytest

from annotations import load_schema
from linemark.geometry.bev import BevSpec
from linemark_studio import labels as L
from linemark_studio.history import History
from linemark_studio.labels_store import LabelStore

SPEC = BevSpec(120, 100, 0.03)


@pytest.fixture()
def store(tmp_path):
    return LabelStore(tmp_path, "seq", load_schema(), SPEC, num_frames=5)


def test_polyline_rasterises_at_type_width(store):
    schema = load_schema()
    lab = L.FrameLabels(frame=0)
    lab, lid = L.add_line(lab, 1, [(10, 20), (80, 20)], 0.15)
    m = L.rasterise_mask(lab, SPEC, schema)
    assert m[20, 45] == 1 and m[20 - 2, 45] == 1 and m[20 + 2, 45] == 1  # 0.15 m / 0.03 = 5 px wide
    assert m[20 - 4, 45] == 0 and m[60, 45] == 0
    lab, _ = L.add_line(lab, 4, [(10, 60), (80, 60)], 0.1)  # virtual boundary: not in the mask
    assert L.rasterise_mask(lab, SPEC, schema)[60, 45] == 0
    lab = L.add_stroke(lab, 0, 3, [(45, 20)])  # eraser
    m2 = L.rasterise_mask(lab, SPEC, schema)
    assert m2[20, 45] == 0 and m2[20, 30] == 1
    lab = L.add_stroke(lab, 3, 2, [(50, 100), (60, 100)])
    assert L.rasterise_mask(lab, SPEC, schema)[100, 55] == 3


def test_vertex_edits_and_stale_rev():
    lab, lid = L.add_line(L.FrameLabels(frame=0), 2, [(0, 0), (10, 0)], 0.15)
    lab = L.insert_vertex(lab, lid, L.nearest_segment_insert_index(lab.line(lid).points_px, (5, 1)), (5, 1))
    assert lab.line(lid).points_px == ((0, 0), (5, 1), (10, 0))
    rev = lab.line(lid).rev
    lab = L.move_vertex(lab, lid, 1, (5, 5), base_rev=rev)
    with pytest.raises(L.ConflictError, match="changed by another client"):
        L.move_vertex(lab, lid, 1, (6, 6), base_rev=rev)
    lab = L.delete_vertex(lab, lid, 0)
    assert len(lab.line(lid).points_px) == 2


def test_autosave_roundtrip_and_revision(store, tmp_path):
    lab = store.apply(0, lambda x: L.add_line(x, 1, [(10, 20), (80, 20)], 0.15)[0])
    assert lab.revision == 1
    lab = store.apply(0, lambda x: L.add_box(x, "front", (100, 50, 10, 5))[0])
    d = json.loads(store.json_path(0).read_text())
    assert d["revision"] == 2 and d["boxes"][0]["xyxy"] == [10, 5, 100, 50]
    import cv2
    m = cv2.imread(str(store.mask_path(0)), cv2.IMREAD_UNCHANGED)
    assert m.shape == SPEC.shape and m[20, 45] == 1
    again = LabelStore(tmp_path, "seq", load_schema(), SPEC, num_frames=5)
    assert again.get(0) == store.get(0)
    assert again.progress().labelled == 1
    assert not list(store.folder.glob("*.tmp"))


def test_conflict_with_another_process_is_detected_and_nothing_overwritten(store, tmp_path):
    store.apply(1, lambda x: L.add_line(x, 1, [(1, 1), (9, 9)], 0.15)[0])
    other = LabelStore(tmp_path, "seq", load_schema(), SPEC, num_frames=5)
    other.apply(1, lambda x: L.add_box(x, "rear", (0, 0, 5, 5))[0])
    theirs = store.json_path(1).read_text()
    with pytest.raises(L.ConflictError, match="changed on disk by another process"):
        store.apply(1, lambda x: L.add_line(x, 2, [(1, 1), (2, 2)], 0.15)[0])
    assert store.json_path(1).read_text() == theirs
    assert len(store.get(1).boxes) == 1  # reloaded theirs
    store.apply(1, lambda x: L.add_line(x, 2, [(1, 1), (2, 2)], 0.15)[0])  # now based on theirs
    assert len(store.get(1).lines) == 2


def test_invalid_json_file_is_reported_and_never_overwritten(store, tmp_path):
    store.apply(2, lambda x: L.add_line(x, 1, [(1, 1), (9, 9)], 0.15)[0])
    store.json_path(2).write_text('{"format": "linemark.labels", oops')
    s2 = LabelStore(tmp_path, "seq", load_schema(), SPEC, num_frames=5)
    assert "not valid JSON" in s2.error(2) and "frame_000002.json" in s2.error(2)
    with pytest.raises(L.LabelError, match="not saved"):
        s2.apply(2, lambda x: L.add_line(x, 1, [(1, 1), (9, 9)], 0.15)[0])
    assert store.json_path(2).read_text() == '{"format": "linemark.labels", oops'
    s2.apply(3, lambda x: L.add_box(x, "left", (0, 0, 5, 5))[0])  # other frames still editable
    assert s2.progress().broken == 1


def test_undo_redo_across_edit_kinds_and_conflict(store):
    h = History()
    for fn, what in [(lambda x: L.add_line(x, 1, [(10, 20), (80, 20)], 0.15)[0], "line"),
                     (lambda x: L.add_box(x, "front", (1, 2, 30, 40))[0], "box"),
                     (lambda x: L.set_review(x, "accepted", "", store.schema), "review")]:
        before = store.get(0)
        h.record(0, before, store.apply(0, fn), what)
    assert store.get(0).review == "accepted"
    h.undo(store)
    h.undo(store)
    assert store.get(0).boxes == () and len(store.get(0).lines) == 1 and store.get(0).review == "unlabelled"
    assert store.mask(0)[20, 45] == 1
    h.undo(store)
    assert store.get(0).is_empty and store.mask(0).max() == 0
    h.redo(store)
    assert len(store.get(0).lines) == 1
    # another client edits: this client's undo must not silently revert it
    store.apply(0, lambda x: L.add_box(x, "rear", (0, 0, 3, 3))[0])
    with pytest.raises(L.ConflictError):
        h.undo(store)
    assert len(store.get(0).boxes) == 1


def test_bad_label_fields_named():
    schema = load_schema()
    base = L.labels_to_dict(L.add_line(L.FrameLabels(frame=0), 1, [(1, 1), (2, 2)], 0.15)[0], "s", SPEC, "m.png")
    bad = json.loads(json.dumps(base))
    bad["lines"][0]["type_id"] = 9
    with pytest.raises(L.LabelError, match=r"f.json: field 'lines\[0\]"):
        L.labels_from_dict(bad, schema, "f.json")
    bad = json.loads(json.dumps(base))
    bad["lines"][0]["points_px"] = [[1, "x"]]
    with pytest.raises(L.LabelError, match="points_px"):
        L.labels_from_dict(bad, schema, "f.json")
    assert L.labels_from_dict(base, schema, "f.json").lines[0].points_px == ((1, 1), (2, 2))
    assert np.isfinite(base["bev"]["ego_u"])


_EDITOR = r"""
import sys
from annotations import load_schema
from linemark.geometry.bev import BevSpec
from linemark_studio import labels as L
from linemark_studio.labels_store import LabelStore
store = LabelStore(sys.argv[1], "seq", load_schema(), BevSpec(120, 100, 0.03), num_frames=5)
print("ready", flush=True)
k = 0
while True:
    f = k % 5
    store.apply(f, lambda x: L.add_line(x, 1 + k % 3, [(k % 90, 5), (k % 90 + 5, 100)], 0.15)[0])
    k += 1
"""


def test_kill_during_autosave_never_corrupts_a_file(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    import cv2

    p = subprocess.Popen([sys.executable, "-c", _EDITOR, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(1.5)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=10)
    store = LabelStore(tmp_path, "seq", load_schema(), SPEC, num_frames=5)
    assert store.errors() == {}
    total = 0
    for f in range(5):
        lab = store.get(f)
        total += len(lab.lines)
        assert lab.revision == len(lab.lines)  # every saved revision is complete
        m = cv2.imread(str(store.mask_path(f)), cv2.IMREAD_UNCHANGED)
        assert m is not None and m.shape == SPEC.shape
    assert total >= 5


_RACER = """
import sys
from annotations import load_schema
from linemark.geometry.bev import BevSpec
from linemark_studio import labels as L
from linemark_studio.labels_store import LabelStore

store = LabelStore(sys.argv[1], "seq", load_schema(), BevSpec(120, 100, 0.03), num_frames=5)
applied = conflicts = 0
print("ready", flush=True)
sys.stdin.readline()                      # start together
for k in range(int(sys.argv[2])):
    while True:
        try:
            store.apply(0, lambda x: L.add_line(x, 1, [(k % 90, 5), (k % 90 + 5, 100)], 0.15)[0])
            applied += 1
            break
        except L.ConflictError:           # the store reloaded the other server's labels: try again on them
            conflicts += 1
print(applied, conflicts, flush=True)
"""


def test_two_servers_editing_one_frame_never_lose_an_edit(tmp_path):
    """Two processes (two studio servers on one annotations folder) add lines to the same frame as fast as
    they can, retrying on a conflict: every edit either lands or is refused with a ConflictError, so the
    file ends with exactly as many lines as both report applied (a check-then-write race would lose some)."""
    import subprocess
    import sys

    n = 40
    procs = [subprocess.Popen([sys.executable, "-c", _RACER, str(tmp_path), str(n)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    results = []
    for p in procs:
        out, _ = p.communicate(timeout=120)
        assert p.returncode == 0
        results.append(tuple(int(x) for x in out.split()))
    assert sum(a for a, _ in results) == 2 * n
    lab = LabelStore(tmp_path, "seq", load_schema(), SPEC, num_frames=5).get(0)
    assert len(lab.lines) == 2 * n, results
    assert lab.revision == 2 * n

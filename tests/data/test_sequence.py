"""The sequence format: round trip, validation on open, truncated/corrupt sequences, lazy open, video."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from linemark.data.frame_io import png_text
from linemark.data.ground_truth import FrameGroundTruth, GtLine, GtVehicle
from linemark.data.sequence import Sequence, SequenceWriter
from linemark.errors import ImageError, LineMarkError, SequenceError
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.landmarks import LandmarkType
from linemark.structures import VehicleBoxes

SPEC = BevSpec(40, 32, 0.45)


def _frame(rng, size, i):
    w, h = size
    imgs = {c: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for c in CAMERA_ORDER}
    mask = rng.integers(0, 4, SPEC.shape, dtype=np.uint8)
    lines = [GtLine(7, LandmarkType.LANE, [[-3.0, 1.5], [4.0, 1.6]], True, "white", 0.15, ""),
             GtLine(1_000_001, LandmarkType.VEHICLE_BOUNDARY, [[-2.0, 3.0], [2.0, 3.0]], False, "white", 0.0, "boundary")]
    vb = VehicleBoxes(np.array([[1.5, 2.5, 10.5, 8.5]]), np.ones(1), np.array([2]), np.array([42]), np.array([False]))
    gt = FrameGroundTruth(lines, mask, vb, np.array([0.25]), [GtVehicle(42, [3.0, 4.0, 0.7], [4.5, 1.8, 1.4], 0.1, False)],
                          np.array([[2.5, 2.5, 9.5, 8.5]]))
    T = np.eye(4)
    T[:2, 3] = (i * 0.3, 0.1 * i)
    return imgs, 0.1 * i, T, gt


def _write(path, n=5, size=(32, 24), ext=".png", force=False, meta=None, poses_missing=()):
    rng = np.random.default_rng(0)
    frames = [_frame(rng, size, i) for i in range(n)]
    with SequenceWriter(path, synthetic_rig(size), SPEC, meta or {"test": 1}, force=force, image_ext=ext) as w:
        for i, (imgs, t, T, gt) in enumerate(frames):
            w.write_frame(imgs, t, None if i in poses_missing else T, gt)
    return frames


def test_round_trip_is_identical(tmp_path):
    frames = _write(tmp_path / "s", poses_missing=(3,))
    seq = Sequence.open(tmp_path / "s")
    assert len(seq) == 5 and seq.report == [] and seq.has_ground_truth and seq.meta == {"test": 1}
    assert seq.bev_spec == SPEC and seq.rig.to_dict() == synthetic_rig((32, 24)).to_dict()
    np.testing.assert_allclose(seq.timestamps_s, [0.0, 0.1, 0.2, 0.3, 0.4])
    assert np.isnan(seq.poses[3]).all() and seq[3].T_world_ego is None
    for i, (imgs, t, T, gt) in enumerate(frames):
        f = seq[i]
        assert f.index == i and f.timestamp_s == pytest.approx(t)
        for c in CAMERA_ORDER:
            np.testing.assert_array_equal(f.images[c], imgs[c])  # PNG: lossless
        if i != 3:
            np.testing.assert_allclose(f.T_world_ego, T)
        g = f.gt
        np.testing.assert_array_equal(g.bev_mask, gt.bev_mask)
        assert [ln.to_dict() for ln in g.lines] == [ln.to_dict() for ln in gt.lines]
        np.testing.assert_allclose(g.vehicles_2d.boxes_xyxy, gt.vehicles_2d.boxes_xyxy)
        assert g.vehicles_2d.track_id.tolist() == [42] and g.vehicles_2d.camera.tolist() == [2]
        assert g.vehicles_2d.parked.tolist() == [False] and g.occlusion.tolist() == [0.25]
        np.testing.assert_allclose(g.visible_xyxy, gt.visible_xyxy)
        assert g.vehicles_3d[0].to_dict() == gt.vehicles_3d[0].to_dict()


def test_every_file_carries_format_and_version(tmp_path):
    _write(tmp_path / "s", n=1)
    for name in ("sequence.json", "rig.json", "odometry.json", "gt/000000.json"):
        d = json.loads((tmp_path / "s" / name).read_text())
        assert d["format"].startswith("linemark.") and d["version"] == 1, name
    assert png_text((tmp_path / "s" / "gt" / "000000_mask.png").read_bytes()) == {"linemark": "linemark.bev_mask version 1"}


def test_jpeg_frames_round_trip_closely(tmp_path):
    rng = np.random.default_rng(1)
    size = (64, 48)
    smooth = {c: np.clip(np.add.outer(np.arange(48), np.arange(64))[..., None] * [1, 2, 3] // 3, 0, 255).astype(np.uint8)
              for c in CAMERA_ORDER}
    with SequenceWriter(tmp_path / "j", synthetic_rig(size), None, {}, has_ground_truth=False) as w:
        w.write_frame(smooth, 0.0)
    seq = Sequence.open(tmp_path / "j")
    assert not seq.has_ground_truth and seq.ground_truth(0) is None
    assert np.abs(seq.image(0, "front").astype(int) - smooth[CAMERA_ORDER[0]]).mean() < 2.0
    del rng


def test_truncated_sequence_reports_and_intact_frames_read(tmp_path):
    _write(tmp_path / "s", n=6)
    root = tmp_path / "s"
    (root / "images" / "left" / "000002.png").unlink()
    (root / "images" / "left" / "000004.png").unlink()
    p = root / "images" / "rear" / "000001.png"
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])  # torn file
    (root / "gt" / "000005_mask.png").unlink()
    seq = Sequence.open(root)
    text = "\n".join(seq.report)
    assert "camera 'left' is missing 2 frame(s): 2, 4" in text
    assert "camera 'rear' has 1 corrupt image(s): 1" in text
    assert "ground truth missing for 1 frame(s): 5" in text
    assert seq.intact_frames == [0, 3, 5]
    assert seq[0].images[CAMERA_ORDER[0]].shape == (24, 32, 3)
    assert seq.image(2, "front").shape == (24, 32, 3)  # other cameras of a broken frame still read
    with pytest.raises(ImageError, match="frame 2 of camera 'left'"):
        seq.images(2)
    with pytest.raises(ImageError, match="frame 1 of camera 'rear'"):
        seq[1]
    assert [f.index for f in seq.iter_intact() if f.index != 5] == [0, 3]


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(version=99), "sequence.json: field 'version' is 99"),
    (lambda d: d.update(format="foo"), "sequence.json: field 'format'"),
    (lambda d: d.update(num_frames=-1), "field 'num_frames'"),
    (lambda d: d.update(image_size=[32]), "field 'image_size'"),
    (lambda d: d.update(image_size=[64, 48]), "rig.json: camera 'front' image_size"),
    (lambda d: d.update(num_frames=9), "odometry.json: field 'timestamps_s' holds 5 values for num_frames 9"),
])
def test_malformed_header_names_file_and_field(tmp_path, edit, match):
    _write(tmp_path / "s")
    p = tmp_path / "s" / "sequence.json"
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d))
    with pytest.raises(SequenceError, match=match):
        Sequence.open(tmp_path / "s")


def test_missing_files_and_bad_gt(tmp_path):
    with pytest.raises(SequenceError, match="not a sequence folder"):
        Sequence.open(tmp_path / "nope")
    _write(tmp_path / "s")
    (tmp_path / "s" / "rig.json").unlink()
    with pytest.raises(LineMarkError, match="rig.json: file not found"):
        Sequence.open(tmp_path / "s")
    _write(tmp_path / "t")
    g = tmp_path / "t" / "gt" / "000001.json"
    d = json.loads(g.read_text())
    d["lines"][0]["type"] = "zebra"
    g.write_text(json.dumps(d))
    seq = Sequence.open(tmp_path / "t")
    with pytest.raises(SequenceError, match="000001.json: field 'lines\\[\\].type' is 'zebra'"):
        seq.ground_truth(1)
    assert seq.ground_truth(0) is not None


def test_writer_refuses_a_different_sequence_and_keeps_files(tmp_path):
    _write(tmp_path / "s", meta={"seed": 1})
    before = {p: p.read_bytes() for p in (tmp_path / "s").rglob("*") if p.is_file()}
    with pytest.raises(SequenceError, match="already holds a different sequence.*--force"):
        _write(tmp_path / "s", meta={"seed": 2})
    assert {p: p.read_bytes() for p in (tmp_path / "s").rglob("*") if p.is_file()} == before
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "notes.txt").write_text("mine")
    with pytest.raises(SequenceError, match="holds other files"):
        _write(tmp_path / "o")
    _write(tmp_path / "s", n=2, meta={"seed": 2}, force=True)
    seq = Sequence.open(tmp_path / "s")
    assert len(seq) == 2 and seq.meta == {"seed": 2} and seq.report == []
    assert not (tmp_path / "s" / "images" / "front" / "000004.png").exists()  # stale frames removed


def test_writer_validates_frames(tmp_path):
    w = SequenceWriter(tmp_path / "s", synthetic_rig((32, 24)), SPEC, {})
    rng = np.random.default_rng(0)
    imgs, t, T, gt = _frame(rng, (32, 24), 0)
    with pytest.raises(ImageError, match="camera 'front' image is"):
        w.write_frame({**imgs, CAMERA_ORDER[0]: imgs[CAMERA_ORDER[0]][:10]}, t, T, gt)
    w.write_frame(imgs, 1.0, T, gt)
    with pytest.raises(SequenceError, match="does not increase"):
        w.write_frame(imgs, 1.0, T, gt)
    w.close()
    assert Sequence.open(tmp_path / "s").header["complete"] is True


def test_unfinished_writer_is_reported(tmp_path):
    rng = np.random.default_rng(0)
    w = SequenceWriter(tmp_path / "s", synthetic_rig((32, 24)), SPEC, {})
    imgs, t, T, gt = _frame(rng, (32, 24), 0)
    w.write_frame(imgs, t, T, gt)  # never closed: header says 0 frames, complete false
    seq = Sequence.open(tmp_path / "s")
    assert any("did not finish" in r for r in seq.report)


def test_10k_frames_open_lazily(tmp_path, monkeypatch):
    """A 10 000-frame sequence opens without opening a single image (they are listed; its speed is
    benchmarks/bench_generate.py's business, not a timed test), reads any frame on demand, and verify() finds
    a torn file."""
    import linemark.data.sequence as sequence_module

    opened: list[str] = []

    def counting(fn):
        def wrapped(path, *a, **k):
            opened.append(str(path))
            return fn(path, *a, **k)
        return wrapped

    monkeypatch.setattr(sequence_module, "looks_intact", counting(sequence_module.looks_intact))
    monkeypatch.setattr(sequence_module, "read_image", counting(sequence_module.read_image))
    _write(tmp_path / "s", n=1, size=(16, 12))
    root = tmp_path / "s"
    n = 10_000
    for cam in CAMERA_ORDER:
        src = root / "images" / cam.value / "000000.png"
        for i in range(1, n):
            os.link(src, root / "images" / cam.value / f"{i:06d}.png")
    odo = json.loads((root / "odometry.json").read_text())
    odo["timestamps_s"] = [0.1 * i for i in range(n)]
    odo["T_world_ego"] = [np.eye(4).tolist()] * n
    (root / "odometry.json").write_text(json.dumps(odo))
    d = json.loads((root / "sequence.json").read_text())
    d.update(num_frames=n, has_ground_truth=False)
    (root / "sequence.json").write_text(json.dumps(d))
    seq = Sequence.open(root)  # long sequence: files listed, not opened
    assert len(seq) == n and seq.report == [] and opened == []
    assert seq[9_999].images[CAMERA_ORDER[0]].shape == (12, 16, 3)
    assert len(opened) == len(CAMERA_ORDER) and all(p.endswith("009999.png") for p in opened)
    bad = root / "images" / "right" / "007000.png"
    bad.unlink()
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)  # torn
    assert seq.verify() and "camera 'right' has 1 corrupt image(s): 7000" in seq.report[-1]
    assert not seq.is_intact(7000) and seq.is_intact(6999)


def test_video_file_per_camera(tmp_path):
    iio = pytest.importorskip("imageio.v3")
    _write(tmp_path / "s", n=4, size=(16, 12))
    root = tmp_path / "s"
    ref = {}
    for cam in CAMERA_ORDER:
        frames = np.stack([Sequence.open(root).image(i, cam) for i in range(4)])
        ref[cam] = frames
    for cam in CAMERA_ORDER:
        iio.imwrite(root / "images" / f"{cam.value}.gif", ref[cam])
        for f in (root / "images" / cam.value).iterdir():
            f.unlink()
        (root / "images" / cam.value).rmdir()
    seq = Sequence.open(root)
    assert seq.report == []
    img = seq.image(2, "left")
    assert img.shape == (12, 16, 3)
    assert np.abs(img.astype(int) - ref[CAMERA_ORDER[2]][2]).mean() < 40  # GIF palette is lossy

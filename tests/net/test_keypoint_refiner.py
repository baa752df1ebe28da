"""The contact key-point refiner (linemark/net/keypoint_refiner.py, linemark/net/model/refiner.py,
linemark/net/train_refiner.py): crops, selection, the exported graph through onnxruntime, its sidecar."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from linemark.errors import ModelError  # noqa: E402
from linemark.geometry.ipm import ground_to_pixel  # noqa: E402
from linemark.geometry.rig import CAMERA_ORDER  # noqa: E402
from linemark.geometry.synthetic_rig import synthetic_rig  # noqa: E402
from linemark.net.keypoint_refiner import (  # noqa: E402
    KeypointRefiner,
    crops_at,
    read_refiner_sidecar,
    write_calibration,
    write_refiner_calibration,
    write_refiner_sidecar,
)
from linemark.net.model.refiner import CROP_PX, ContactRefiner  # noqa: E402
from linemark.net.sidecar import file_sha256  # noqa: E402
from linemark.net.train_refiner import export_onnx  # noqa: E402
from linemark.structures import VehicleBoxes  # noqa: E402

SIZE = (320, 240)


@pytest.fixture(scope="module")
def refiner_file(tmp_path_factory):
    """A small untrained refiner (seeded), exported like train_refiner does, and its torch model."""
    torch.manual_seed(0)
    model = ContactRefiner(width=8).eval()
    path = tmp_path_factory.mktemp("ref") / "refiner.onnx"
    check = np.random.default_rng(0).uniform(0, 255, (4, 3, CROP_PX, CROP_PX)).astype(np.float32)
    err = export_onnx(torch, model, path, CROP_PX, check)
    assert err < 1e-3
    write_refiner_sidecar(path, CROP_PX, {"command": "test", "options": {}})
    return path, model


def _views(seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (SIZE[1], SIZE[0], 3), dtype=np.uint8) for _ in CAMERA_ORDER]


def test_crops_are_the_views_pixels_with_zeros_outside():
    views = _views()
    uv = np.array([[100.7, 50.2], [3.5, 230.9]])
    crops, origin = crops_at(views, uv, np.array([2, 0]), 32)
    assert crops.shape == (2, 32, 32, 3) and crops.dtype == np.uint8
    assert origin.tolist() == [[84, 34], [-13, 214]]
    assert np.array_equal(crops[0], views[2][34:66, 84:116])
    # the second crop leaves the image on the left and at the bottom: zeros there, the view's pixels elsewhere
    assert np.array_equal(crops[1][:26, 13:], views[0][214:240, 0:19])
    assert not crops[1][:, :13].any() and not crops[1][26:].any()


def _boxes_beside(rig):
    """Boxes in the left camera: a parked car 3 m beside the ego (refined), the same car 20 m ahead (too far), one
    not parked, one with a low score, one without a key point."""
    cam = rig.cameras[CAMERA_ORDER[2]]
    near = ground_to_pixel(cam, np.array([[0.5, 3.0]]))[0]
    far = ground_to_pixel(cam, np.array([[20.0, 3.0]]))[0]
    uv = np.array([near, far, near, near, [np.nan, np.nan]], np.float32)
    n = len(uv)
    return VehicleBoxes(np.tile([[10, 10, 60, 60]], (n, 1)), np.array([0.9, 0.9, 0.9, 0.2, 0.9]), np.full(n, 2),
                        parked=np.array([True, True, False, True, True]), contact_uv=uv)


def test_only_the_cars_the_boundary_line_can_use_are_refined_by_the_graph(refiner_file):
    path, model = refiner_file
    rig = synthetic_rig(SIZE)
    ref = KeypointRefiner.load(path)
    assert ref.crop_px == CROP_PX and ref.keypoint_std_m is None
    boxes = _boxes_beside(rig)
    assert np.isfinite(boxes.contact_uv[:2]).all()
    assert ref.select(boxes, rig).tolist() == [True, False, False, False, False]
    assert ref.select(boxes, None).tolist() == [True, True, False, False, False]      # no rig: wherever it lies
    views = _views()
    out, ms = ref.refine(views, boxes, rig)
    assert ms >= 0
    assert np.array_equal(out.contact_uv[1:4], boxes.contact_uv[1:4]) and np.isnan(out.contact_uv[4]).all()
    for f in ("boxes_xyxy", "scores", "camera", "parked", "track_id"):
        assert np.array_equal(getattr(out, f), getattr(boxes, f))
    # the refined key point is the crop's origin plus the graph's output (the same as torch's)
    crops, origin = crops_at(views, boxes.contact_uv[:1], boxes.camera[:1], CROP_PX)
    with torch.no_grad():
        want = origin[0] + model(torch.from_numpy(crops.transpose(0, 3, 1, 2).astype(np.float32))).numpy()[0]
    assert np.allclose(out.contact_uv[0], want, atol=1e-3)
    assert not np.allclose(out.contact_uv[0], boxes.contact_uv[0])
    # nothing selected: the same object back
    none = VehicleBoxes(boxes.boxes_xyxy[1:], boxes.scores[1:], boxes.camera[1:], parked=boxes.parked[1:],
                        contact_uv=boxes.contact_uv[1:])
    assert ref.refine(views, none, rig)[0] is none


def test_a_bad_sidecar_names_the_file_and_the_field(refiner_file, tmp_path):
    path, _ = refiner_file
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(path.read_bytes())
    side = json.loads(path.with_suffix(".json").read_text())
    for field, value in (("format", "linemark.model"), ("crop_px", 30), ("version", 9)):
        bad.with_suffix(".json").write_text(json.dumps({**side, field: value}))
        with pytest.raises(ModelError, match=rf"bad\.json: field '{field}'"):
            KeypointRefiner.load(bad)
    bad.with_suffix(".json").write_text(json.dumps({**side, "crop_px": 64}))     # valid, but not the graph's
    with pytest.raises(ModelError, match="crop_px"):
        KeypointRefiner.load(bad)
    with pytest.raises(ModelError, match="not found"):
        KeypointRefiner.load(tmp_path / "missing.onnx")


def test_calibrations_are_kept_for_this_refiner_file_only(refiner_file, tmp_path):
    src, _ = refiner_file
    path = tmp_path / "r.onnx"
    path.write_bytes(src.read_bytes())
    path.with_suffix(".json").write_text(src.with_suffix(".json").read_text())
    section = {"keypoint_std_m": [0.3, 0.3, 0.2, 0.2], "bias_share": 0.2, "network_sha256": "n" * 64}
    before = path.with_suffix(".json").read_text()
    with pytest.raises(ModelError, match="refiner_sha256"):
        write_refiner_calibration(path, "keypoints", {**section, "refiner_sha256": "0" * 64})
    with pytest.raises(ModelError, match="keypoint_std_m"):
        write_refiner_calibration(path, "keypoints", {**section, "keypoint_std_m": [0.3, -1, 0.2, 0.2],
                                                      "refiner_sha256": file_sha256(path)})
    assert path.with_suffix(".json").read_text() == before
    write_refiner_calibration(path, "keypoints", {**section, "refiner_sha256": file_sha256(path)})
    write_refiner_calibration(path, "contact", {"angled_outward_m": 0.1, "network_sha256": "n" * 64,
                                                "refiner_sha256": file_sha256(path)})
    ref = KeypointRefiner.load(path)
    assert ref.keypoint_std_m == (0.3, 0.3, 0.2, 0.2) and ref.keypoint_bias_share == 0.2
    assert ref.contact_angled_outward_m == 0.1 and ref.contact_refined_outward_m is None   # (optional: not measured)
    # the refiner's own cars' shift (session 36) beside it: read back, and a bad one refused with the file unchanged
    good = {"angled_outward_m": 0.1, "refined_outward_m": 0.04, "network_sha256": "n" * 64, "refiner_sha256": file_sha256(path)}
    write_refiner_calibration(path, "contact", good)
    assert KeypointRefiner.load(path).contact_refined_outward_m == 0.04
    kept = path.with_suffix(".json").read_text()
    with pytest.raises(ModelError, match="contact.refined_outward_m"):
        write_refiner_calibration(path, "contact", {**good, "refined_outward_m": 1.5})
    assert path.with_suffix(".json").read_text() == kept
    assert read_refiner_sidecar(path)["keypoints"]["network_sha256"] == "n" * 64


def test_write_calibration_goes_to_the_refiners_sidecar_naming_both_files(refiner_file, tmp_path):
    """With a refiner, a calibration measured with a network lands in the refiner's sidecar with both files' hashes
    (the network's sidecar is not touched); an unknown field is refused."""
    path, _ = refiner_file
    net = tmp_path / "net.onnx"
    net.write_bytes(b"a network")
    p = write_calibration(net, KeypointRefiner.load(path), "contact", {"angled_outward_m": 0.2})
    assert p == path.with_suffix(".json")
    section = read_refiner_sidecar(path)["contact"]
    assert section["network_sha256"] == file_sha256(net) and section["refiner_sha256"] == file_sha256(path)
    assert KeypointRefiner.load(path).contact_angled_outward_m == 0.2
    assert not net.with_suffix(".json").exists()
    with pytest.raises(ValueError, match="unknown"):
        write_calibration(net, None, "noise", {})


def test_training_offsets_normal_and_a_wide_share_over_the_disc():
    """The training crops' offsets: normal and clipped at MAX_JITTER_PX, and with a wide share that share uniform
    over the disc of --wide-px (reaching past 30 px, never past the radius); the same generator seed gives the same."""
    from linemark.net.train_refiner import MAX_JITTER_PX, _offsets

    normal = _offsets(torch, 20000, 10.0, torch.Generator().manual_seed(0)).numpy()
    assert np.abs(normal).max() <= MAX_JITTER_PX and 9.0 < normal.std() < 11.0
    wide = _offsets(torch, 20000, 10.0, torch.Generator().manual_seed(0), wide_share=0.4, wide_px=44).numpy()
    r = np.hypot(wide[:, 0], wide[:, 1])
    assert r.max() <= 44 + 1 and 0.17 < (r > 30).mean() < 0.26       # 0.4 * (1 - (30 / 44)^2) = 0.21
    again = _offsets(torch, 20000, 10.0, torch.Generator().manual_seed(0), wide_share=0.4, wide_px=44).numpy()
    assert np.array_equal(wide, again)


def test_train_refiner_writes_a_loadable_refiner_with_its_validation(tmp_path, capsys):
    """python -m linemark.net.train_refiner on two tiny generated sequences: the ONNX and its sidecar (command,
    sample counts, validation before / after), loadable; a bad --out is refused before any work."""
    from linemark.net.train_refiner import main

    out = tmp_path / "r.onnx"
    args = ["--out", str(out), "--data-root", str(tmp_path / "data"), "--presets", "default", "--seqs-per-preset", "1",
            "--frames", "3", "--val-frames", "2", "--render-size", "320x240", "--every", "1", "--steps", "3",
            "--batch", "4", "--width", "8", "--no-progress"]
    assert main([*args[2:], "--out", str(tmp_path / "r.txt")]) == 2
    assert "expected a .onnx path" in capsys.readouterr().err and not (tmp_path / "data").exists()
    assert main([*args, "--wide-share", "1.5"]) == 2
    assert "--wide-share" in capsys.readouterr().err and not (tmp_path / "data").exists()
    assert main(args) == 0
    side = read_refiner_sidecar(out)
    t = side["training"]
    assert t["command"].startswith("python -m linemark.net.train_refiner --out") and t["options"]["steps"] == 3
    assert t["samples"]["train"] > 0 and t["samples"]["val"] > 0 and t["onnx_parity_px"] < 0.05
    assert set(t["metrics"]) == {"cars", "offset", "refined"} and side["onnx_sha256"] == file_sha256(out)
    assert KeypointRefiner.load(out).crop_px == CROP_PX
    assert "lateral error median" in capsys.readouterr().out


def test_the_perception_cache_keeps_the_network_outputs_and_the_refiner_runs_on_them(refiner_file, tmp_path):
    """NetPerception with a refiner through CachedNetPerception: the cache files hold the network's own key points,
    and a cached run gives the same refined boxes as an uncached one."""
    from _linemark_toy import write_toy_sequence

    from linemark.data.sequence import Sequence
    from linemark.net.frame_cache import CachedNetPerception, _load
    from linemark.net.keypoint_refiner import RefineSelection
    from linemark.pipeline import NetPerception, Pipeline, PipelineConfig

    path, _ = refiner_file
    seq = Sequence.open(write_toy_sequence(tmp_path / "toy", frames=2, image_size=SIZE))
    assert NetPerception(refiner=path).refiner.path == path and NetPerception(refiner=None).refiner is None
    # (the toy's boxes score below the fitting's 0.5 and its cars are 7 m out: a selection that takes them all)
    wide = RefineSelection(min_score=0.0, min_lateral_m=0.0, max_lateral_m=100.0, max_along_m=100.0)
    plain = NetPerception(refiner=KeypointRefiner.load(path, selection=wide))
    cached = CachedNetPerception(NetPerception(refiner=KeypointRefiner.load(path, selection=wide)), tmp_path / "cache", seq)
    pipe = Pipeline(seq.rig, seq.bev_spec, PipelineConfig(), plain)
    Pipeline(seq.rig, seq.bev_spec, PipelineConfig(), cached)            # (binds the rig of the wrapped one)
    assert plain.rig is seq.rig and cached.inner.rig is seq.rig
    frame = seq[0]
    bev = pipe.stitcher.stitch(frame.images_list())
    _, net_boxes, _ = plain.network(frame, bev)
    _, want, _ = plain(frame, bev, seq.bev_spec)
    moved = plain.refiner.select(net_boxes, seq.rig)
    assert moved.any() and not np.allclose(want.contact_uv[moved], net_boxes.contact_uv[moved])
    for _ in range(2):                          # inferred and written, then read back
        _, got, t = cached(frame, bev, seq.bev_spec)
        assert np.array_equal(got.contact_uv, want.contact_uv, equal_nan=True) and t["postprocess"] > 0
    stored = _load(cached.folder / "000000.npz")[1]
    assert np.array_equal(stored.contact_uv, net_boxes.contact_uv, equal_nan=True)
    assert (cached.hits, cached.misses) == (1, 1)

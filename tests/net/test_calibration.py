"""The class-weight calibration of the segmentation argmax: exact fitting, sidecar field, runtime, command."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from linemark.errors import ModelError
from linemark.net.calibration import (
    WEIGHT_GRID,
    CalibrationSet,
    ClassCalibration,
    fit_class_weights,
    line_iou,
)
from linemark.net.postprocess import argmax_classes, bev_masks


def _softmax(z):
    e = np.exp(z - z.max(0, keepdims=True))
    return (e / e.sum(0, keepdims=True)).astype(np.float32)


def _brute_confusion(frames, w, C=4):
    out = np.zeros((C, C), np.int64)
    for p, g in frames:
        q = (p * np.asarray(w, np.float32)[:, None, None]).argmax(0)
        keep = g != 255
        out += np.bincount(g[keep].astype(int) * C + q[keep], minlength=C * C).reshape(C, C)
    return out


def _random_frames(n=3, h=20, w=24, seed=0):
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(n):
        g = rng.integers(0, 4, (h, w)).astype(np.uint8)
        g[0, :5] = 255                                   # hidden paint: not scored
        z = rng.normal(0, 1.5, (4, h, w))
        z[g.clip(0, 3), np.arange(h)[:, None], np.arange(w)[None, :]] += 1.0
        frames.append((_softmax(z), g))
    return frames


def test_reduced_set_scores_exactly_like_the_full_argmax():
    frames = _random_frames()
    cs = CalibrationSet()
    for p, g in frames:
        cs.add(p, g)
    assert 0 < cs.free_pixels < sum((g != 255).sum() for _, g in frames)   # some pixels are fixed
    halves = [CalibrationSet(), CalibrationSet()]
    for k, (p, g) in enumerate(frames):
        halves[k % 2].add(p, g)
    merged = CalibrationSet.merged(halves)
    assert merged.frames == len(frames)
    for w in [(1, 1, 1, 1), (1, 0.1, 5, 1), (1, 0.35, 2, 0.35), (1, 5, 0.1, 0.1)]:
        np.testing.assert_array_equal(cs.confusion(w), _brute_confusion(frames, w))
        np.testing.assert_array_equal(merged.confusion(w), _brute_confusion(frames, w))


def test_fit_thins_an_over_painted_class():
    """Class 1 (parking) is over-painted: its probability wins one pixel beside every labelled line. The
    fit lowers its weight and the IoU rises; classes without a bias keep theirs near 1."""
    h, w = 40, 40
    g = np.zeros((h, w), np.uint8)
    g[:, 10:12] = 1
    g[:, 25:27] = 3
    z = np.zeros((4, h, w))
    z[0] = 2.0
    z[1, :, 10:12], z[0, :, 10:12] = 3.0, 0.0
    z[3, :, 25:27], z[0, :, 25:27] = 3.0, 0.0
    z[1, :, 9], z[1, :, 12] = 2.3, 2.3                   # edge pixels: parking slightly above background
    p = _softmax(z)
    weights, before, after = fit_class_weights([(p, g)])
    assert weights[0] == 1.0
    assert weights[1] < 1.0
    assert after[0] == pytest.approx(1.0) and before[0] == pytest.approx(0.5)
    assert after[2] == pytest.approx(1.0)                # median: perfect before and after
    assert np.isnan(before[1])                           # lane: neither labelled nor predicted
    assert all(x in WEIGHT_GRID or x == 1.0 for x in weights)


def test_line_iou_and_bad_input():
    conf = np.array([[10, 1, 0, 0], [1, 3, 0, 0], [0, 0, 0, 0], [0, 0, 0, 2]])
    np.testing.assert_allclose(line_iou(conf)[[0, 2]], [3 / 5, 1.0])
    assert np.isnan(line_iou(conf)[1])
    cs = CalibrationSet()
    with pytest.raises(ValueError, match="do not match"):
        cs.add(np.zeros((3, 4, 4), np.float32), np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="outside"):
        cs.add(np.full((4, 2, 2), 0.25, np.float32), np.full((2, 2), 7, np.uint8))
    with pytest.raises(ValueError, match="no frames"):
        CalibrationSet().fit()


def test_weighted_argmax_matches_numpy_and_keeps_the_probabilities():
    p, _ = _random_frames(1, 30, 31, seed=3)[0]
    w = (1.0, 0.35, 5.0, 0.35)
    np.testing.assert_array_equal(argmax_classes(p, w), (p * np.asarray(w, np.float32)[:, None, None]).argmax(0))
    np.testing.assert_array_equal(argmax_classes(p, (1, 1, 1, 1)), p.argmax(0))
    m = bev_masks(p, (60, 62), w)
    assert m.labels.shape == (60, 62)
    np.testing.assert_array_equal(bev_masks(p, None, w).probs, p)          # probabilities untouched
    with pytest.raises(ValueError, match="3 weights for 4 classes"):
        argmax_classes(p, (1, 1, 1))


def test_sidecar_field_is_validated():
    side = {"onnx_sha256": "abc"}
    assert ClassCalibration.from_sidecar(side, "m.json", 4) is None
    ok = ClassCalibration((1, 0.5, 2, 1), "abc").to_dict()
    c = ClassCalibration.from_sidecar({**side, "calibration": ok}, "m.json", 4)
    assert c.class_weights == (1.0, 0.5, 2.0, 1.0)
    for bad in ([1, 2, 3], [1, -1, 1, 1], [1, "x", 1, 1], [1, float("nan"), 1, 1]):
        with pytest.raises(ModelError, match=r"m.json: field 'calibration.class_weights'"):
            ClassCalibration.from_sidecar({**side, "calibration": {**ok, "class_weights": bad}}, "m.json", 4)
    with pytest.raises(ModelError, match=r"field 'calibration.onnx_sha256'"):
        ClassCalibration.from_sidecar({**side, "calibration": {**ok, "onnx_sha256": "def"}}, "m.json", 4)
    with pytest.raises(ModelError, match=r"field 'calibration' must be an object"):
        ClassCalibration.from_sidecar({**side, "calibration": [1, 2]}, "m.json", 4)


@pytest.fixture()
def shipped_copy(tmp_path):
    from linemark.net.runtime import MODELS_DIR
    for ext in (".onnx", ".json"):
        shutil.copy(MODELS_DIR / f"small{ext}", tmp_path / f"small{ext}")
    side = json.loads((tmp_path / "small.json").read_text())
    side.pop("calibration", None)
    (tmp_path / "small.json").write_text(json.dumps(side))
    return tmp_path / "small.onnx"


def test_runtime_applies_the_sidecar_weights(shipped_copy):
    from linemark.net.runtime import LineMarkRuntime
    from linemark.net.sidecar import file_sha256, write_calibration

    rng = np.random.default_rng(0)
    fish = [rng.integers(0, 255, (192, 256, 3), dtype=np.uint8) for _ in range(4)]
    bev = np.full((240, 192, 3), 90, np.uint8)
    bev[:, 90:93] = 235                                  # a white stripe
    plain = LineMarkRuntime.load(shipped_copy)
    assert plain.calibration is None and plain.class_weights is None
    out0 = plain.infer(fish, bev)
    w = (1.0, 0.2, 5.0, 5.0)
    write_calibration(shipped_copy, ClassCalibration(w, file_sha256(shipped_copy)).to_dict())
    rt = LineMarkRuntime.load(shipped_copy)
    assert rt.class_weights == w
    out1 = rt.infer(fish, bev)
    np.testing.assert_array_equal(out1.masks.probs, out0.masks.probs)
    np.testing.assert_array_equal(out1.masks.labels, argmax_classes(out0.masks.probs, w))
    np.testing.assert_array_equal(rt.infer(fish, bev, calibrated=False).masks.labels, out0.masks.labels)
    assert not np.array_equal(out1.masks.labels, out0.masks.labels)      # the weights do change the stripe
    rt.calibrated = False
    np.testing.assert_array_equal(rt.infer(fish, bev).masks.labels, out0.masks.labels)
    np.testing.assert_array_equal(rt.infer(fish, bev, calibrated=True).masks.labels, out1.masks.labels)
    with pytest.raises(ModelError, match="another model file"):
        write_calibration(shipped_copy, ClassCalibration(w, "0" * 64).to_dict())
    write_calibration(shipped_copy, None)
    assert LineMarkRuntime.load(shipped_copy).calibration is None


def test_calibrate_command_writes_dry_runs_and_removes(shipped_copy, tmp_path, capsys):
    from linemark.cli import main

    side = shipped_copy.with_suffix(".json")
    before = side.read_bytes()
    args = ["calibrate", "--model", str(shipped_copy), "--root", str(tmp_path / "calib"), "--seqs", "1",
            "--frames", "2", "--presets", "default", "--no-progress"]
    assert main(args + ["--dry-run", "--json", str(tmp_path / "r.json")]) == 0
    assert side.read_bytes() == before
    rep = json.loads((tmp_path / "r.json").read_text())
    assert set(rep["presets"]) == {"default"} and len(rep["class_weights"]) == 4
    assert "class weights" in capsys.readouterr().out
    assert main(args) == 0
    cal = json.loads(side.read_text())["calibration"]
    assert cal["class_weights"] == rep["class_weights"]
    assert cal["fitted_on"]["seed_base"] == 980_000 and cal["fitted_on"]["frames"] == 2
    from linemark.net.runtime import LineMarkRuntime
    # rendered like the model's training data by default
    assert cal["fitted_on"]["render_size"] == list(LineMarkRuntime.load(shipped_copy).training_render_size)
    assert "--render-size" not in cal["fitted_on"]["command"] and "--root" in cal["fitted_on"]["command"]
    assert main(["calibrate", "--model", str(shipped_copy), "--remove"]) == 0
    assert "calibration" not in json.loads(side.read_text())
    assert main(["calibrate", "--model", str(shipped_copy), "--root", str(tmp_path / "calib"), "--presets", "snowy"]) == 2
    assert "unknown preset(s) snowy" in capsys.readouterr().err
    assert main(["calibrate", "--model", str(shipped_copy), "--render-size", "big", "--dry-run"]) == 2
    assert "--render-size: expected WIDTHxHEIGHT" in capsys.readouterr().err


def test_the_pipeline_fits_on_the_plain_argmax_unless_asked(shipped_copy):
    """NetPerception hands the fitting the plain argmax of a calibrated model; calibrated_masks=True the
    calibrated labels (linemark eval --calibrated-masks)."""
    from types import SimpleNamespace

    from linemark.net.runtime import LineMarkRuntime
    from linemark.net.sidecar import file_sha256, write_calibration
    from linemark.pipeline import NetPerception

    rng = np.random.default_rng(1)
    views = [rng.integers(0, 255, (192, 256, 3), dtype=np.uint8) for _ in range(4)]
    frame = SimpleNamespace(index=0, images_list=lambda: views)
    bev = np.full((240, 192, 3), 90, np.uint8)
    bev[:, 90:93] = 235
    # weights that move at least one pixel whatever the model: parking weighted just past the pixel where
    # it comes nearest to background among the pixels background wins (a fixed set of weights need not
    # move any pixel of this made-up input with every model)
    probs = NetPerception(LineMarkRuntime.load(shipped_copy))(frame, bev, None)[0].probs
    bg = argmax_classes(probs) == 0
    assert bg.any()
    w = (1.0, float(2.0 * (probs[0][bg] / probs[1][bg]).min()), 1.0, 1.0)
    write_calibration(shipped_copy, ClassCalibration(w, file_sha256(shipped_copy)).to_dict())
    rt = LineMarkRuntime.load(shipped_copy)
    plain, _, _ = NetPerception(rt)(frame, bev, None)
    calib, _, _ = NetPerception(rt, calibrated_masks=True)(frame, bev, None)
    np.testing.assert_array_equal(plain.labels, argmax_classes(plain.probs))
    np.testing.assert_array_equal(calib.labels, argmax_classes(plain.probs, w))
    assert not np.array_equal(plain.labels, calib.labels)
    assert rt.calibrated          # the runtime's own setting is left as it was


def test_keypoint_noise_in_the_sidecar_reaches_the_pipeline(shipped_copy):
    from linemark.fitting import FittingConfig
    from linemark.geometry.bev import BevSpec
    from linemark.geometry.synthetic_rig import synthetic_rig
    from linemark.net.runtime import LineMarkRuntime
    from linemark.net.sidecar import file_sha256, write_keypoint_noise
    from linemark.pipeline import GtPerception, NetPerception, Pipeline, PipelineConfig

    side = json.loads(shipped_copy.with_suffix(".json").read_text())
    side.pop("keypoints", None)
    shipped_copy.with_suffix(".json").write_text(json.dumps(side))
    rig, spec = synthetic_rig((640, 480)), BevSpec()
    plain = NetPerception(LineMarkRuntime.load(shipped_copy))
    assert plain.keypoint_std_m is None
    assert Pipeline(rig, spec, PipelineConfig(), plain).config.fitting.keypoint_std_m is None
    sha = file_sha256(shipped_copy)
    write_keypoint_noise(shipped_copy, {"keypoint_std_m": [0.5, 0.5, 0.3, 0.3], "onnx_sha256": sha})
    net = NetPerception(LineMarkRuntime.load(shipped_copy))
    assert net.keypoint_std_m == (0.5, 0.5, 0.3, 0.3)
    assert Pipeline(rig, spec, PipelineConfig(), net).config.fitting.keypoint_std_m == (0.5, 0.5, 0.3, 0.3)
    # a config that names its own noise keeps it; ground truth has none (exact key points)
    mine = PipelineConfig(fitting=FittingConfig(keypoint_std_m=(0.4, 0.4, 0.2, 0.2)))
    assert Pipeline(rig, spec, mine, net).config.fitting.keypoint_std_m == (0.4, 0.4, 0.2, 0.2)
    assert Pipeline(rig, spec, PipelineConfig(), GtPerception()).config.fitting.keypoint_std_m is None
    # bad fields: refused before anything is written, naming the file and the field
    before = shipped_copy.with_suffix(".json").read_text()
    with pytest.raises(ModelError, match="another model file"):
        write_keypoint_noise(shipped_copy, {"keypoint_std_m": [0.5, 0.5, 0.3, 0.3], "onnx_sha256": "0" * 64})
    with pytest.raises(ModelError, match=r"small.json: field 'keypoints.keypoint_std_m'"):
        write_keypoint_noise(shipped_copy, {"keypoint_std_m": [0.5, 0.0, 0.3, 0.3], "onnx_sha256": sha})
    assert shipped_copy.with_suffix(".json").read_text() == before
    side = json.loads(before)
    side["keypoints"]["keypoint_std_m"] = [0.5, 0.5]
    shipped_copy.with_suffix(".json").write_text(json.dumps(side))
    with pytest.raises(ModelError, match=r"field 'keypoints.keypoint_std_m'"):
        LineMarkRuntime.load(shipped_copy)


def test_bias_share_and_angled_shift_in_the_sidecar_reach_the_pipeline(shipped_copy):
    from linemark.backend import BackendConfig
    from linemark.fitting import FittingConfig
    from linemark.geometry.bev import BevSpec
    from linemark.geometry.synthetic_rig import synthetic_rig
    from linemark.net.runtime import LineMarkRuntime
    from linemark.net.sidecar import file_sha256, write_contact_calibration, write_keypoint_noise
    from linemark.pipeline import GtPerception, NetPerception, Pipeline, PipelineConfig

    side_path = shipped_copy.with_suffix(".json")
    side = json.loads(side_path.read_text())
    side.pop("keypoints", None)
    side.pop("contact", None)
    side_path.write_text(json.dumps(side))
    rig, spec = synthetic_rig((640, 480)), BevSpec()
    # a model without them: the stages read None as 0 (no bias share, no shift)
    bare = Pipeline(rig, spec, PipelineConfig(), NetPerception(LineMarkRuntime.load(shipped_copy))).config
    assert bare.backend.car_bias_share is None and bare.fitting.contact_angled_outward_m is None
    sha = file_sha256(shipped_copy)
    write_keypoint_noise(shipped_copy, {"keypoint_std_m": [0.5, 0.5, 0.3, 0.3], "bias_share": 0.3, "onnx_sha256": sha})
    write_contact_calibration(shipped_copy, {"angled_outward_m": 0.18, "onnx_sha256": sha})
    net = NetPerception(LineMarkRuntime.load(shipped_copy))
    assert (net.keypoint_bias_share, net.contact_angled_outward_m) == (0.3, 0.18)
    cfg = Pipeline(rig, spec, PipelineConfig(), net).config
    assert cfg.backend.car_bias_share == 0.3 and cfg.fitting.contact_angled_outward_m == 0.18
    # a config's own values win; ground truth has none
    mine = PipelineConfig(fitting=FittingConfig(contact_angled_outward_m=0.0), backend=BackendConfig(car_bias_share=0.5))
    cfg = Pipeline(rig, spec, mine, net).config
    assert cfg.backend.car_bias_share == 0.5 and cfg.fitting.contact_angled_outward_m == 0.0
    gt = Pipeline(rig, spec, PipelineConfig(), GtPerception()).config
    assert gt.backend.car_bias_share is None and gt.fitting.contact_angled_outward_m is None
    # a refiner's own cars' shift (contact_refined_outward_m) is taken the same way, and a config's own wins
    from linemark.pipeline import resolve_config

    class WithRefiner(GtPerception):
        contact_refined_outward_m = 0.04

    assert resolve_config(PipelineConfig(), WithRefiner()).fitting.contact_refined_outward_m == 0.04
    own = PipelineConfig(fitting=FittingConfig(contact_refined_outward_m=0.0))
    assert resolve_config(own, WithRefiner()).fitting.contact_refined_outward_m == 0.0
    assert resolve_config(PipelineConfig(), GtPerception()).fitting.contact_refined_outward_m is None
    # bad fields are refused before anything is written, naming the file and the field
    before = side_path.read_text()
    with pytest.raises(ModelError, match=r"small.json: field 'keypoints.bias_share'"):
        write_keypoint_noise(shipped_copy, {"keypoint_std_m": [0.5, 0.5, 0.3, 0.3], "bias_share": 1.5, "onnx_sha256": sha})
    with pytest.raises(ModelError, match=r"small.json: field 'contact.angled_outward_m'"):
        write_contact_calibration(shipped_copy, {"angled_outward_m": -0.1, "onnx_sha256": sha})
    with pytest.raises(ModelError, match="another model file"):
        write_contact_calibration(shipped_copy, {"angled_outward_m": 0.1, "onnx_sha256": "0" * 64})
    assert side_path.read_text() == before
    side = json.loads(before)
    side["contact"]["angled_outward_m"] = "far"
    side_path.write_text(json.dumps(side))
    with pytest.raises(ModelError, match=r"field 'contact.angled_outward_m'"):
        LineMarkRuntime.load(shipped_copy)

"""The refiner's spread output (linemark/net/refiner_spread.py) and its use: the refined boxes' contact_spread_px,
the sidecar's spread table."""

from __future__ import annotations

import io
import json
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from linemark.errors import ModelError  # noqa: E402
from linemark.net.keypoint_refiner import KeypointRefiner, crops_at, write_refiner_sidecar  # noqa: E402
from linemark.net.model.refiner import CROP_PX, ContactRefiner  # noqa: E402
from linemark.net.refiner_spread import SPREAD_OUTPUT, add_spread_output, main, spread_from_grid, upgrade  # noqa: E402
from linemark.net.sidecar import file_sha256  # noqa: E402
from linemark.net.train_refiner import export_onnx  # noqa: E402
from linemark.structures import VehicleBoxes  # noqa: E402


def _model(seed: int = 0) -> ContactRefiner:
    torch.manual_seed(seed)
    return ContactRefiner(width=8).eval()


def _plain_export(model, path) -> None:
    """The refiner exported as before the spread output existed (``uv`` alone), with its sidecar."""
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(model, torch.zeros(1, 3, CROP_PX, CROP_PX), buf, input_names=["crops"], output_names=["uv"],
                          dynamic_axes={"crops": {0: "n"}, "uv": {0: "n"}}, opset_version=17, dynamo=False)
    path.write_bytes(buf.getvalue())
    write_refiner_sidecar(path, CROP_PX, {"command": "test", "options": {}})
    side = json.loads(path.with_suffix(".json").read_text())
    side["outputs"] = {"uv": ["n", 2]}
    side["keypoints"] = {"keypoint_std_m": [0.3, 0.3, 0.2, 0.2], "bias_share": 0.2,
                         "refiner_sha256": file_sha256(path), "network_sha256": "n" * 64}
    path.with_suffix(".json").write_text(json.dumps(side))


def test_spread_of_a_grid_is_the_std_of_its_cell_centres():
    g = CROP_PX // 4
    p = np.zeros((3, g, g))
    p[0, 5, 7] = 1.0                                           # one cell: no spread
    p[1, 5, 7] = p[1, 5, 9] = 0.5                              # two cells 8 px apart in x: std 4 px
    p[2] = 1.0 / g ** 2                                        # uniform: sqrt(2) x the std of a uniform 0..96
    c = (np.arange(g) + 0.5) * 4
    assert spread_from_grid(p, CROP_PX) == pytest.approx([0.0, 4.0, np.sqrt(2 * c.var())])


def test_the_exported_graph_gives_the_spread_of_its_own_softmax(tmp_path):
    model = _model()
    path = tmp_path / "r.onnx"
    check = np.random.default_rng(0).uniform(0, 255, (6, 3, CROP_PX, CROP_PX)).astype(np.float32)
    assert export_onnx(torch, model, path, CROP_PX, check) < 1e-3
    import onnxruntime as ort

    uv, spread = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(["uv", SPREAD_OUTPUT],
                                                                                          {"crops": check})
    with torch.no_grad():
        want = spread_from_grid(model.grid(torch.from_numpy(check)).numpy(), CROP_PX)
    assert spread.shape == (6,) and spread == pytest.approx(want, abs=1e-2)
    assert (spread > 0).all()
    # a graph with the output already, or without the softmax, is refused
    with pytest.raises(ModelError, match="already"):
        add_spread_output(onnx.load(str(path)), CROP_PX)
    m = onnx.load(str(path))
    m.graph.output.pop()                                       # (the spread output, to try again)
    for n in m.graph.node:
        if n.op_type == "Softmax":
            n.op_type = "Sigmoid"
    with pytest.raises(ModelError, match="Softmax"):
        add_spread_output(m, CROP_PX)


def test_upgrade_adds_the_output_keeps_uv_and_moves_the_calibrations_to_the_new_file(tmp_path, capsys):
    model = _model(1)
    path = tmp_path / "old.onnx"
    _plain_export(model, path)
    old = KeypointRefiner.load(path)
    assert not old.has_spread
    views = [np.random.default_rng(k).integers(0, 256, (240, 320, 3), dtype=np.uint8) for k in range(4)]
    uv = np.array([[100.0, 120.0], [200.0, 60.0]])
    cam = np.array([2, 3])
    before, spread0 = old.refine_uv_spread(views, uv, cam)
    assert np.isnan(spread0).all()

    assert main([str(path)]) == 0
    assert "added" in capsys.readouterr().out
    new = KeypointRefiner.load(path)
    assert new.has_spread
    after, spread = new.refine_uv_spread(views, uv, cam)
    assert np.array_equal(after, before)                       # uv bit-identical
    crops, _ = crops_at(views, uv, cam, CROP_PX)
    with torch.no_grad():
        want = spread_from_grid(model.grid(torch.from_numpy(crops.transpose(0, 3, 1, 2).astype(np.float32))).numpy(),
                                CROP_PX)
    assert spread == pytest.approx(want, abs=1e-2)
    side = json.loads(path.with_suffix(".json").read_text())
    assert side["onnx_sha256"] == file_sha256(path) == side["keypoints"]["refiner_sha256"]
    assert side["outputs"][SPREAD_OUTPUT] == ["n"]
    assert new.keypoint_std_m == (0.3, 0.3, 0.2, 0.2)           # the calibration still loads for the new file

    # a second upgrade is refused and changes nothing
    data = path.read_bytes()
    assert main([str(path)]) == 2
    assert "already" in capsys.readouterr().err
    assert path.read_bytes() == data
    with pytest.raises(ModelError, match="already"):
        upgrade(path)

    # the refined boxes carry the spread, the others keep NaN
    boxes = VehicleBoxes(np.array([[80, 80, 140, 130], [0, 0, 10, 10]], np.float32), np.array([0.9, 0.9]),
                         np.array([2, 2]), parked=np.array([True, False]),
                         contact_uv=np.array([[100.0, 120.0], [5.0, 5.0]]))
    out, _ = new.refine(views, boxes, None)
    assert np.isfinite(out.contact_spread_px[0]) and np.isnan(out.contact_spread_px[1])
    assert out[np.array([0])].contact_spread_px[0] == out.contact_spread_px[0]
    assert VehicleBoxes.concat([out, out]).contact_spread_px.shape == (4,)


def test_a_spread_table_needs_the_spread_output_and_is_checked(tmp_path):
    model = _model(2)
    path = tmp_path / "old.onnx"
    _plain_export(model, path)
    side = json.loads(path.with_suffix(".json").read_text())
    table = {"x_m": [0.05, 0.2, 0.6], "std_m": [0.07, 0.15, 0.4]}
    side["keypoints"]["spread_std"] = table
    path.with_suffix(".json").write_text(json.dumps(side))
    with pytest.raises(ModelError, match=r"old\.json: field 'keypoints.spread_std' needs the graph's output 'spread'"):
        KeypointRefiner.load(path)
    side["keypoints"].pop("spread_std")
    path.with_suffix(".json").write_text(json.dumps(side))
    upgrade(path)
    side = json.loads(path.with_suffix(".json").read_text())
    for bad in ({"x_m": [0.2, 0.1], "std_m": [0.1, 0.2]}, {"x_m": [0.1, 0.2], "std_m": [0.1, 0.0]},
                {"x_m": [0.1], "std_m": [0.1]}, {"x_m": [0.1, 0.2]}, [0.1, 0.2]):
        side["keypoints"]["spread_std"] = bad
        path.with_suffix(".json").write_text(json.dumps(side))
        with pytest.raises(ModelError, match=r"field 'keypoints.spread_std'"):
            KeypointRefiner.load(path)
    side["keypoints"]["spread_std"] = table
    path.with_suffix(".json").write_text(json.dumps(side))
    ref = KeypointRefiner.load(path)
    assert ref.keypoint_spread_std == ((0.05, 0.2, 0.6), (0.07, 0.15, 0.4))
    # the pipeline takes it as the fitting's table (a value set in the config wins)
    from linemark.fitting.config import FittingConfig
    from linemark.pipeline import PipelineConfig, resolve_config

    class P:
        keypoint_std_m = (0.3, 0.3, 0.2, 0.2)
        keypoint_spread_std = ref.keypoint_spread_std

    assert resolve_config(PipelineConfig(), P()).fitting.keypoint_spread_std == ref.keypoint_spread_std
    own = PipelineConfig(fitting=FittingConfig(keypoint_spread_std=((0.0, 1.0), (0.1, 0.2))))
    assert resolve_config(own, P()).fitting.keypoint_spread_std == ((0.0, 1.0), (0.1, 0.2))


def test_the_shipped_refiner_gives_the_spread_and_its_table():
    from linemark.net.keypoint_refiner import SHIPPED_REFINER, read_refiner_sidecar

    ref = KeypointRefiner.load()
    assert ref.has_spread and ref.keypoint_spread_std is not None
    xs, sd = ref.keypoint_spread_std
    assert np.all(np.diff(xs) > 0) and np.all(np.diff(sd) >= 0)
    side = read_refiner_sidecar(SHIPPED_REFINER)
    sha = file_sha256(SHIPPED_REFINER)
    assert side["onnx_sha256"] == sha == side["keypoints"]["refiner_sha256"] == side["contact"]["refiner_sha256"]

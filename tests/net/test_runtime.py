from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from linemark.errors import ModelError
from linemark.net.runtime import MODELS_DIR, LineMarkRuntime, NetOutputs
from linemark.structures import BevMasks, VehicleBoxes


@pytest.fixture(scope="module")
def nano_model(tmp_path_factory):
    torch = pytest.importorskip("torch")
    from linemark.net.export import export_onnx
    from linemark.net.model import build_model
    from linemark.net.registry import get_config
    torch.manual_seed(0)
    p = tmp_path_factory.mktemp("models") / "nano.onnx"
    export_onnx(build_model(get_config("nano")), p, check=False)
    return p


def _frames(w=256, h=192, bev=(240, 192), seed=0):
    rng = np.random.default_rng(seed)
    return ([rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for _ in range(4)],
            rng.integers(0, 255, (*bev, 3), dtype=np.uint8))


def test_infer_types_and_resizing(nano_model):
    rt = LineMarkRuntime.load(nano_model)
    assert rt.input_size == (128, 96) and rt.bev_shape == (120, 96) and rt.config.name == "nano"
    fish, bev = _frames()
    out = rt.infer(fish, bev, score_threshold=0.0)
    assert isinstance(out, NetOutputs) and isinstance(out.masks, BevMasks) and isinstance(out.vehicles, VehicleBoxes)
    assert out.masks.probs.shape == (4, 240, 192) and out.masks.labels.shape == (240, 192)
    np.testing.assert_allclose(out.masks.probs.sum(0), 1.0, atol=1e-4)
    assert set(out.timings_ms) == {"preprocess", "inference", "postprocess"}
    b = out.vehicles.boxes_xyxy  # threshold 0: peaks everywhere, mapped to 256x192 pixels
    assert len(b) > 0 and b[:, 0::2].max() <= 256 and b[:, 1::2].max() <= 192 and b[:, 2:].max() > 128
    assert set(np.unique(out.vehicles.camera)) <= {0, 1, 2, 3}


def test_bad_inputs_name_what_is_wrong(nano_model):
    rt = LineMarkRuntime.load(nano_model)
    fish, bev = _frames()
    with pytest.raises(ModelError, match="4 fisheye images"):
        rt.infer(fish[:3], bev)
    with pytest.raises(ModelError, match="bev.*aspect"):
        rt.infer(fish, np.zeros((200, 200, 3), np.uint8))
    with pytest.raises(ModelError, match=r"fisheye\[1\].*aspect"):
        rt.infer([fish[0], np.zeros((100, 300, 3), np.uint8), fish[2], fish[3]], bev)
    with pytest.raises(ModelError, match=r"fisheye\[2\].*uint8"):
        rt.infer([fish[0], fish[1], fish[2].astype(np.float32), fish[3]], bev)
    with pytest.raises(ModelError, match="aspect"):
        rt.check_compatible((1920, 1080), (240, 192), source="rig.json")


def test_missing_and_corrupt_model_files(tmp_path, nano_model):
    with pytest.raises(ModelError, match="not found"):
        LineMarkRuntime.load(tmp_path / "nothing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x08\x07garbage" * 10)
    shutil.copy(nano_model.with_suffix(".json"), bad.with_suffix(".json"))
    with pytest.raises(ModelError, match="bad.onnx"):
        LineMarkRuntime.load(bad)
    nos = tmp_path / "nosidecar.onnx"
    shutil.copy(nano_model, nos)
    with pytest.raises(ModelError, match="sidecar"):
        LineMarkRuntime.load(nos)
    # a sidecar that promises other input shapes than the graph has (model/rig mismatch)
    mism = tmp_path / "mism.onnx"
    shutil.copy(nano_model, mism)
    side = nano_model.with_suffix(".json").read_text().replace('"fisheye": [\n   4,\n   3,\n   96,', '"fisheye": [\n   4,\n   3,\n   97,')
    mism.with_suffix(".json").write_text(side)
    with pytest.raises(ModelError, match="input 'fisheye'"):
        LineMarkRuntime.load(mism)


def _run_without_torch(code: str) -> str:
    prog = "import sys\nsys.modules['torch'] = None\n" + textwrap.dedent(code)
    r = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_runtime_runs_without_torch(nano_model):
    out = _run_without_torch(f"""
        import numpy as np, linemark
        from linemark.net.runtime import LineMarkRuntime
        rt = LineMarkRuntime.load({str(nano_model)!r})
        o = rt.infer([np.zeros((96, 128, 3), np.uint8)] * 4, np.zeros((120, 96, 3), np.uint8))
        print(o.masks.labels.shape, 'torch' in sys.modules and sys.modules['torch'] is not None)
    """)
    assert out.strip() == "(120, 96) False"


SHIPPED = MODELS_DIR / "small.onnx"


@pytest.mark.skipif(not SHIPPED.is_file(), reason="shipped model not exported yet")
def test_shipped_model_without_torch():
    assert SHIPPED.stat().st_size <= 20 * 1024 * 1024
    out = _run_without_torch("""
        import numpy as np
        from linemark.net.runtime import LineMarkRuntime
        rt = LineMarkRuntime.load()
        assert rt.config.name == 'small', rt.config.name
        W, H = rt.input_size
        o = rt.infer([np.full((H, W, 3), 90, np.uint8)] * 4, np.full((*rt.bev_shape, 3), 90, np.uint8))
        print(o.masks.probs.shape)
    """)
    assert out.strip() == "(4, 240, 192)"


class _OverlapSpy:
    """Wraps an onnxruntime session and records the largest number of run() calls in flight at once."""

    def __init__(self, session):
        import threading
        import time
        self._s, self._lock, self._time = session, threading.Lock(), time
        self.active = self.peak = 0

    def run(self, *a, **k):
        with self._lock:
            self.active += 1
            self.peak = max(self.peak, self.active)
        try:
            self._time.sleep(0.02)       # keep the call open long enough for the other thread to arrive
            return self._s.run(*a, **k)
        finally:
            with self._lock:
                self.active -= 1

    def __getattr__(self, name):
        return getattr(self._s, name)


@pytest.mark.parametrize("exclusive,peak", [(True, 1), (False, 2)])
def test_exclusive_runtime_runs_one_graph_at_a_time_with_the_same_outputs(nano_model, exclusive, peak):
    import threading
    ref = LineMarkRuntime.load(nano_model).infer(*_frames(), score_threshold=0.0)
    rt = LineMarkRuntime.load(nano_model, threads=1, spinning=False, exclusive=exclusive)
    spy = _OverlapSpy(rt._session)
    rt._session = spy
    outs, barrier = [], threading.Barrier(2)

    def work():
        barrier.wait()
        for _ in range(3):
            outs.append(rt.infer(*_frames(), score_threshold=0.0))

    th = [threading.Thread(target=work) for _ in range(2)]
    [t.start() for t in th]
    [t.join() for t in th]
    assert spy.peak == peak and len(outs) == 6
    for o in outs:
        np.testing.assert_array_equal(o.masks.labels, ref.masks.labels)
        np.testing.assert_allclose(o.masks.probs, ref.masks.probs, atol=1e-6)
        assert o.timings_ms["inference"] >= 0


def test_training_render_size_comes_from_the_sidecar(nano_model, tmp_path):
    import json

    assert LineMarkRuntime.load(nano_model).training_render_size == (640, 480)   # no training options: the old default
    m = tmp_path / "m.onnx"
    shutil.copy(nano_model, m)
    side = json.loads(nano_model.with_suffix(".json").read_text())
    side["training"] = {"options": {"render_size": [1280, 960]}}
    m.with_suffix(".json").write_text(json.dumps(side))
    assert LineMarkRuntime.load(m).training_render_size == (1280, 960)

"""LineMarkNet inference with onnxruntime only (no torch): pre-processing, the ONNX graph, post-processing.

    rt = LineMarkRuntime.load()                 # the shipped 'small' model in linemark/models/
    out = rt.infer(fisheye_4_rgb, bev_rgb)      # -> NetOutputs(masks: BevMasks, vehicles: VehicleBoxes, timings_ms)

The masks' labels are the argmax of the probabilities weighted per class when the sidecar holds a
calibration (``linemark calibrate``, :mod:`linemark.net.calibration`); ``rt.calibrated = False`` turns it off.

Images of another size than the model input are resized (boxes are mapped back to the caller's pixels,
masks to the caller's BEV size). Wrong counts, dtypes or a BEV of another aspect ratio raise
:class:`~linemark.errors.ModelError` naming what is wrong.
"""

from __future__ import annotations

import os
import threading
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from linemark.errors import ModelError
from linemark.net.calibration import ClassCalibration
from linemark.net.data_plan import RENDER_SIZE
from linemark.net.postprocess import bev_masks, decode_centernet
from linemark.net.preprocess import resize_for_network, to_network
from linemark.net.registry import REGISTRY, NetConfig
from linemark.net.sidecar import (
    contact_angled_outward,
    keypoint_bias_share,
    keypoint_std,
    read_sidecar,
    sidecar_path,
)
from linemark.structures import BevMasks, VehicleBoxes

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
DEFAULT_MODEL = "small"
ASPECT_TOLERANCE = 0.02  # BEV: same ground extent required
FISHEYE_ASPECT_TOLERANCE = 0.25  # fisheye views are stretched to the input size (real rigs: 1.19..1.5)


@dataclass(frozen=True)
class NetOutputs:
    """``masks`` at the BEV resolution given to :meth:`LineMarkRuntime.infer`; ``vehicles`` in the pixels of
    the fisheye images given (camera = CAMERA_ORDER index); ``timings_ms``: preprocess, inference,
    postprocess."""

    masks: BevMasks
    vehicles: VehicleBoxes
    timings_ms: dict[str, float] = field(default_factory=dict)


def resolve_model_path(path_or_name: str | os.PathLike | None) -> Path:
    """None -> shipped default; a registry name -> ``linemark/models/<name>.onnx``; else a file path."""
    if path_or_name is None:
        path_or_name = DEFAULT_MODEL
    s = str(path_or_name)
    if s in REGISTRY and not Path(s).exists():
        return MODELS_DIR / f"{s}.onnx"
    return Path(path_or_name)


def _check_rgb(img: object, what: str) -> np.ndarray:
    if not isinstance(img, np.ndarray):
        raise ModelError(f"{what}: expected a numpy array, got {type(img).__name__}")
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ModelError(f"{what}: expected RGB uint8 (H, W, 3), got {img.dtype} {img.shape}")
    return img


def open_session(path: Path, threads: int, spinning: bool = True):
    """An onnxruntime CPU session of the ONNX file ``path`` (``threads`` intra-op threads, one inter-op; ``spinning``
    False: no busy-waiting between runs); :class:`ModelError` naming the file when it is not a readable model."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    if not spinning:
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise ModelError(f"{path}: not a readable ONNX model ({str(exc).splitlines()[0][:160]})") from None


class LineMarkRuntime:
    """An onnxruntime session of an exported LineMarkNet plus its sidecar; use :meth:`load`."""

    def __init__(self, session, sidecar: dict, path: Path, exclusive: bool = False) -> None:
        self._session = session
        self._graph_lock = threading.Lock() if exclusive else nullcontext()
        self.sidecar = sidecar
        self.path = path
        self.config = NetConfig.from_dict(sidecar["config"], str(path))
        self.output_names = [o.name for o in session.get_outputs()]
        # a model with the contact heatmap snaps its regressed key points to its peaks (False: the
        # regression alone, for ablations; models without the heatmap are unaffected)
        self.snap_contacts = True
        # the class weights before the segmentation's argmax (linemark calibrate); False: the plain argmax
        self.calibration = ClassCalibration.from_sidecar(sidecar, str(sidecar_path(path)), self.config.num_classes)
        self.calibrated = self.calibration is not None
        # the vehicle key points' ground noise per camera (front, rear, left, right; m), None if not measured:
        # the pipeline's boundary line weights and re-centres its rows with it (FittingConfig.keypoint_std_m)
        self.keypoint_std_m = keypoint_std(sidecar.get("keypoints"), str(sidecar_path(path)))
        # ... the share of that noise that is a bias of the car (BackendConfig.car_bias_share), and how far its
        # refined cars in angled rows land inward (FittingConfig.contact_angled_outward_m); None if not measured
        self.keypoint_bias_share = keypoint_bias_share(sidecar.get("keypoints"), str(sidecar_path(path)))
        self.contact_angled_outward_m = contact_angled_outward(sidecar.get("contact"), str(sidecar_path(path)))

    @property
    def class_weights(self) -> tuple[float, ...] | None:
        """The weights :meth:`infer` applies before the argmax, or None (plain argmax)."""
        return self._weights(self.calibrated)

    def _weights(self, calibrated: bool) -> tuple[float, ...] | None:
        return self.calibration.class_weights if calibrated and self.calibration is not None else None

    @classmethod
    def load(cls, path_or_name: str | os.PathLike | None = None, threads: int = 2,
             spinning: bool = True, exclusive: bool = False) -> LineMarkRuntime:
        """Open a model (see :func:`resolve_model_path`); :class:`ModelError` on a missing/corrupt file.

        ``spinning`` False turns onnxruntime's intra-op busy-waiting off: the same outputs, a little
        slower alone, but no thread burning a core between runs (interactive use, shared machines).
        ``exclusive`` True runs one graph at a time when several threads call :meth:`infer` (pre- and
        post-processing still overlap): on a machine where the threads share a core with other work,
        two graphs time-sliced on one core evict each other's activations from the cache, and each
        costs more CPU than when it runs alone."""
        path = resolve_model_path(path_or_name)
        if not path.is_file():
            raise ModelError(f"{path}: model file not found")
        side = read_sidecar(path)
        sess = open_session(path, threads, spinning)
        inputs = {i.name: list(i.shape) for i in sess.get_inputs()}
        for name, shape in side["inputs"].items():
            if inputs.get(name) != list(shape):
                raise ModelError(f"{path}: input '{name}' has shape {inputs.get(name)}, the sidecar field "
                                 f"'inputs.{name}' says {shape}")
        return cls(sess, side, path, exclusive)

    # ------------------------------------------------------------------ sizes
    @property
    def input_size(self) -> tuple[int, int]:
        """(W, H) of each fisheye input."""
        return tuple(self.config.fisheye_size)  # type: ignore[return-value]

    @property
    def bev_shape(self) -> tuple[int, int]:
        """(H, W) of the network's BEV input."""
        return tuple(self.config.bev_size)  # type: ignore[return-value]

    @property
    def training_render_size(self) -> tuple[int, int]:
        """(W, H) of the rendered views of the model's training data (sidecar ``training.options.render_size``;
        ``data_plan.RENDER_SIZE``, 640x480, for models exported before the option existed)."""
        size = ((self.sidecar.get("training") or {}).get("options") or {}).get("render_size") or RENDER_SIZE
        return int(size[0]), int(size[1])

    def check_compatible(self, image_size: tuple[int, int], bev_shape: tuple[int, int], source: str = "rig") -> None:
        """ModelError unless fisheye images of ``image_size`` (W, H) and a BEV of ``bev_shape`` (H, W) fit
        the model's inputs. Sizes are resized; the BEV aspect must match within 2 % (another aspect is
        another ground extent), the fisheye aspect within 25 % (views are stretched)."""
        W, H = self.input_size
        if abs(image_size[0] / image_size[1] - W / H) > FISHEYE_ASPECT_TOLERANCE * W / H:
            raise ModelError(f"{source}: fisheye image size {image_size[0]}x{image_size[1]} does not match the "
                             f"model input aspect {W}x{H} ({self.path.name})")
        bh, bw = self.bev_shape
        if abs(bev_shape[0] / bev_shape[1] - bh / bw) > ASPECT_TOLERANCE * bh / bw:
            raise ModelError(f"{source}: BEV {bev_shape[1]}x{bev_shape[0]} (WxH) does not match the model's BEV "
                             f"aspect {bw}x{bh} ({self.path.name})")

    # ------------------------------------------------------------------ inference
    def infer(self, fisheye: list[np.ndarray], bev: np.ndarray, score_threshold: float = 0.3,
              top_k: int = 50, calibrated: bool | None = None) -> NetOutputs:
        """Four (H, W, 3) uint8 RGB views in CAMERA_ORDER and a (Hb, Wb, 3) uint8 RGB BEV -> :class:`NetOutputs`.
        ``calibrated``: the masks' labels with the calibration's class weights (True) or the plain argmax
        (False); None: as ``self.calibrated``."""
        t0 = time.perf_counter()
        if not isinstance(fisheye, (list, tuple)) or len(fisheye) != 4:
            n = len(fisheye) if hasattr(fisheye, "__len__") else "?"
            raise ModelError(f"infer: expected 4 fisheye images (front, rear, left, right), got {n}")
        views = [_check_rgb(im, f"fisheye[{i}]") for i, im in enumerate(fisheye)]
        bev = _check_rgb(bev, "bev")
        W, H = self.input_size
        bh, bw = self.bev_shape
        for i, v in enumerate(views):
            self.check_compatible((v.shape[1], v.shape[0]), (bh, bw), source=f"fisheye[{i}]")
        self.check_compatible((W, H), bev.shape[:2], source="bev")
        x_fish = to_network(np.stack([resize_for_network(v, (H, W)) for v in views]), self.config.mean, self.config.std)
        x_bev = to_network(resize_for_network(bev, (bh, bw))[None], self.config.mean, self.config.std)
        t1 = time.perf_counter()
        outs, graph_ms = self._run(x_fish, x_bev)
        t2 = time.perf_counter()
        if "seg_probs" in outs:
            weights = self._weights(self.calibrated if calibrated is None else calibrated)
            masks = bev_masks(outs["seg_probs"][0], bev.shape[:2], weights)
        else:
            masks = BevMasks.from_labels(np.zeros(bev.shape[:2], np.uint8), self.config.num_classes)
        if "heatmap" in outs:
            parts = []
            for i, v in enumerate(views):
                sx, sy = v.shape[1] / W, v.shape[0] / H
                kp = outs["contact"][i:i + 1] if "contact" in outs else None
                kh = outs["kp_heatmap"][i:i + 1] if "kp_heatmap" in outs and self.snap_contacts else None
                ko = outs["kp_offset"][i:i + 1] if "kp_offset" in outs else None
                d = decode_centernet(outs["heatmap"][i:i + 1], outs["offset"][i:i + 1], outs["wh"][i:i + 1],
                                     self.config.det_stride, top_k, score_threshold, (sx, sy),
                                     (v.shape[1], v.shape[0]), contact=kp, kp_heat=kh, kp_off=ko)
                parts.append(VehicleBoxes(d.boxes_xyxy, d.scores, np.full(len(d), i, np.int8), contact_uv=d.contact_uv))
            vehicles = VehicleBoxes.concat(parts)
        else:
            vehicles = VehicleBoxes.empty()
        t3 = time.perf_counter()
        return NetOutputs(masks, vehicles, {"preprocess": (t1 - t0) * 1e3, "inference": graph_ms,
                                            "postprocess": (t3 - t2) * 1e3})

    def run_raw(self, x_fish: np.ndarray, x_bev: np.ndarray) -> dict[str, np.ndarray]:
        """The graph on already normalised tensors (benchmarks, parity tests)."""
        return self._run(x_fish, x_bev)[0]

    def _run(self, x_fish: np.ndarray, x_bev: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        """The graph's outputs by name and its run time (ms), which leaves out any wait for another
        thread's graph (``exclusive``)."""
        with self._graph_lock:
            t0 = time.perf_counter()
            outs = self._session.run(None, {"fisheye": x_fish, "bev": x_bev})
            ms = (time.perf_counter() - t0) * 1e3
        return dict(zip(self.output_names, outs, strict=False)), ms

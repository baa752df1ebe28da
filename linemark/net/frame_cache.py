"""The network's outputs per frame on disk: re-score a sequence under other fitting or backend settings
(``linemark eval SEQ --perception-cache DIR --set ...``) without running the network again.

Layout::

    DIR/<sequence folder>-<sha256 of its sequence.json, 12 hex>/<sha256 of the ONNX file, 12 hex>-<argmax|calibrated>-s<score threshold>/<index:06d>.npz

Each file (compressed) holds one frame: the segmentation's labels (H, W) uint8 (the class ids the fitting reads), the vehicle
boxes (every :class:`~linemark.structures.VehicleBoxes` field) and the network's stage times (ms). A cached frame
comes back with those stage times (the report is the one an uncached run gives) and with one-hot probabilities
(:meth:`~linemark.structures.BevMasks.from_labels`): the softmax is not kept, and nothing after the network but
``linemark calibrate`` reads it. Another model, another score threshold, the calibrated labels or a regenerated
sequence go to another folder. Files are written atomically; one that cannot be read is inferred again and replaced. The cache holds the
network's own outputs: a perception with a key-point refiner (:class:`~linemark.pipeline.NetPerception`) refines
the cached boxes on every read, so one cache serves runs with and without it.
"""

from __future__ import annotations

import functools
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from linemark.fileio import atomic_write_bytes
from linemark.net.sidecar import file_sha256
from linemark.structures import BevMasks, VehicleBoxes

_BOX_FIELDS = ("boxes_xyxy", "scores", "camera", "track_id", "parked", "contact_uv")


def cache_folder(root: str | Path, seq, model_path: str | Path, calibrated: bool, score_threshold: float) -> Path:
    """The folder of ``seq``'s frames (an opened ``Sequence``) from the ONNX model at ``model_path``."""
    seq_key = f"{Path(seq.root).name}-{file_sha256(Path(seq.root) / 'sequence.json')[:12]}"
    st = Path(model_path).stat()
    model_key = (f"{_sha256(str(Path(model_path).resolve()), st.st_mtime_ns, st.st_size)[:12]}-"
                 f"{'calibrated' if calibrated else 'argmax'}-s{score_threshold:g}")
    return Path(root) / seq_key / model_key


@functools.lru_cache(maxsize=16)
def _sha256(path: str, mtime_ns: int, size: int) -> str:
    """file_sha256 of ``path``, once per version of the file (its mtime and size are part of the key)."""
    return file_sha256(path)


class CachedNetPerception:
    """A :class:`~linemark.pipeline.NetPerception` whose outputs are read from (or, the first time, written to)
    :func:`cache_folder`. Every other attribute is the wrapped perception's (its key-point noise model, ...).
    ``hits`` / ``misses``: frames read from the cache / inferred in this run."""

    def __init__(self, inner, root: str | Path, seq) -> None:
        self.inner = inner
        self.folder = cache_folder(root, seq, inner.runtime.path, inner.calibrated_masks, inner.score_threshold)
        self.hits = 0
        self.misses = 0

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def __call__(self, frame, bev, spec):
        masks, vehicles, timings = self._network(frame, bev, spec)
        refine = getattr(self.inner, "refine", None)          # (the key-point refiner runs on the cached outputs)
        if refine is not None:
            vehicles, timings = refine(frame, vehicles, timings)
        return masks, vehicles, timings

    def _network(self, frame, bev, spec):
        path = self.folder / f"{int(frame.index):06d}.npz"
        if path.exists():
            try:
                out = _load(path)
                self.hits += 1
                return out
            except (OSError, ValueError, KeyError, zipfile.BadZipFile):
                pass            # unreadable (an interrupted copy, another format): infer again and replace it
        network = getattr(self.inner, "network", None)
        masks, vehicles, timings = network(frame, bev) if network is not None else self.inner(frame, bev, spec)
        _save(path, masks.labels, vehicles, timings)
        self.misses += 1
        return masks, vehicles, timings


def _save(path: Path, labels: np.ndarray, vehicles: VehicleBoxes, timings: dict[str, float]) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, labels=np.asarray(labels, np.uint8), timings=np.array(json.dumps(timings)),
             **{k: getattr(vehicles, k) for k in _BOX_FIELDS})
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())


def _load(path: Path) -> tuple[BevMasks, VehicleBoxes, dict[str, float]]:
    with np.load(path, allow_pickle=False) as z:
        labels = z["labels"]
        if labels.ndim != 2 or labels.dtype != np.uint8:
            raise ValueError(f"{path}: field 'labels' is {labels.dtype} {labels.shape}, expected (H, W) uint8")
        vehicles = VehicleBoxes(**{k: z[k] for k in _BOX_FIELDS})
        timings = {str(k): float(v) for k, v in json.loads(str(z["timings"])).items()}
    return BevMasks.from_labels(labels), vehicles, timings

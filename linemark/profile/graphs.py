"""Find the ONNX graph of a network configuration for counting: a file, the shipped model, or an export.

``resolve_graph("small")`` returns the shipped ``linemark/models/small.onnx``; a registry name without a
shipped file (``paper``, ``nano``) is exported once with torch through ``linemark.net.export.export_onnx``
(the shipped export path: TorchScript exporter, opset 17; random weights) into the cache and its weights
are then dropped: counting needs shapes only, so the cached graph
of the 555-GMAC ``paper`` configuration is about 1 MB instead of 190 MB. Exporting needs torch; counting
does not.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import onnx

from linemark.errors import ModelError
from linemark.paths import cache_dir
from linemark.profile.opcount import load_model
from linemark.source_hash import source_hash

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


class ExportUnavailable(ModelError):
    """A registry config has no shipped graph and torch is not installed to export one."""


@dataclass(frozen=True)
class GraphSource:
    """An ONNX file and the network input sizes read from its graph inputs."""

    name: str
    path: Path
    fisheye_size: tuple[int, int] | None  # (W, H) of the [4, 3, H, W] input
    bev_size: tuple[int, int] | None  # (H, W) of the [1, 3, H, W] input
    exported: bool = False


def input_sizes(model: onnx.ModelProto) -> tuple[tuple[int, int] | None, tuple[int, int] | None]:
    """(fisheye (W, H), BEV (H, W)) from graph inputs named ``fisheye``/``bev`` (else: 4-view / 1-view 4-D)."""
    inits = {i.name for i in model.graph.initializer}
    fish = bev = None
    for vi in model.graph.input:
        if vi.name in inits:
            continue
        dims = [d.dim_value if d.HasField("dim_value") else 0 for d in vi.type.tensor_type.shape.dim]
        if len(dims) != 4 or not dims[2] or not dims[3]:
            continue
        if vi.name == "fisheye" or (fish is None and dims[0] == 4 and vi.name != "bev"):
            fish = (dims[3], dims[2])
        elif vi.name == "bev" or (bev is None and dims[0] == 1):
            bev = (dims[2], dims[3])
    return fish, bev


def _source(name: str, path: Path, exported: bool = False) -> GraphSource:
    fish, bev = input_sizes(load_model(path))
    return GraphSource(name, path, fish, bev, exported)


def _strip_weights(path: Path) -> None:
    """Rewrite ``path`` with its large initializers as (deleted) external data: shapes stay, bytes go."""
    m = onnx.load(str(path))
    side = path.with_suffix(".weights")
    onnx.save_model(m, str(path), save_as_external_data=True, all_tensors_to_one_file=True,
                    location=side.name, size_threshold=1024)
    side.unlink(missing_ok=True)


def _export_key(config: dict) -> str:
    """Cache key: the config and the source of the model and its export with the modules they import (a code
    change re-exports; :func:`~linemark.source_hash.source_hash`)."""
    return source_hash(("linemark.net.model", "linemark.net.export"),
                       extra=json.dumps(config, sort_keys=True, default=str).encode())


def export_config(name: str, out_dir: Path | None = None, progress: bool = True) -> Path:
    """Export registry config ``name`` (random weights) to a weight-less ONNX graph; cached by config."""
    from linemark.net.registry import get_config

    cfg = get_config(name)
    key = _export_key(cfg.to_dict())
    out_dir = out_dir or cache_dir() / "profile"
    path = out_dir / f"{name}-{key}.onnx"
    if path.is_file():
        return path
    try:
        import torch

        from linemark.net.export import export_onnx
        from linemark.net.model import build_model
    except ImportError as exc:
        raise ExportUnavailable(f"config '{name}': exporting it for counting needs torch ({exc}); "
                         "pass an .onnx file with --model instead") from None
    if progress:
        print(f"exporting config '{name}' to ONNX for counting (once; cached in {out_dir}) ...", flush=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".{path.stem}.{os.getpid()}.onnx"
    torch.manual_seed(0)
    try:
        # the shipped export path (same wrapper, opset and exporter), without the onnxruntime parity run
        export_onnx(build_model(cfg), tmp, check=False,
                    training={"note": "untrained (random weights), exported by linemark.profile for counting"})
        _strip_weights(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
        tmp.with_suffix(".json").unlink(missing_ok=True)
    return path


def resolve_graph(name_or_path: str, progress: bool = True) -> GraphSource:
    """A path to an .onnx file, or a registry name (shipped model preferred, else an export)."""
    p = Path(name_or_path)
    if p.suffix == ".onnx" or os.sep in name_or_path or p.is_file():
        return _source(p.stem, p)
    shipped = MODELS_DIR / f"{name_or_path}.onnx"
    if shipped.is_file():
        return _source(name_or_path, shipped)
    from linemark.net.registry import get_config

    get_config(name_or_path)  # ConfigError naming the choices
    return _source(name_or_path, export_config(name_or_path, progress=progress), exported=True)

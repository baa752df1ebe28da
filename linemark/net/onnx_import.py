"""Read a shipped LineMarkNet ONNX file back into trainable torch weights (a fine-tune's starting point).

Only the ONNX file ships (``linemark/models/small.onnx``); the training checkpoints stay in the run folders that
trained them. To fine-tune the shipped model without them, this module inverts the export
(:func:`linemark.net.export.export_onnx`):

1. the graph is rebuilt from the sidecar's config (``small.json``) and put in its inference form (the vehicle
   head fused, :class:`~linemark.net.model.decoders.FusedCenterNetHead`);
2. a **probe** of it is exported the same way, with every weight drawn at random and every batch norm an identity
   (weight 1, running mean 0, running variance ``1 - eps``; its bias drawn at random). The probe's graph must be
   the shipped one, node by node and initializer by initializer (same names, shapes and operators: the same code
   and exporter made it), else the file is refused;
3. each initializer of the probe is traced back to the torch tensor it came from: by its name where the exporter
   kept it, else by its values (correlation > 0.999 with exactly one tensor of that shape): a ``MatMul`` weight is
   a ``Linear`` weight transposed; a ``Conv`` weight and bias the exporter folded a batch norm into are the conv's
   weight and that batch norm's bias (an identity norm leaves them as they were);
4. the shipped values are put where their probe twins came from. A folded conv gets the folded weight, its batch
   norm the folded bias as its bias, weight 1, running mean 0 and running variance ``1 - eps``: the same function
   in eval mode. The fused head is unfused (:meth:`FusedCenterNetHead.unfuse`);
5. the imported model is exported again and run next to the shipped file by onnxruntime on random inputs: the
   largest output difference is reported (float summation order: about 1e-5), and a difference over
   ``tolerance`` refuses the import.

**The batch norms' statistics are gone** (the export folded them into the convs), so the imported weights are
the shipped function only with the batch norms in eval mode: a fine-tune from them must keep them there
(``linemark train --init MODEL.onnx`` does, ``TrainOptions.freeze_bn``).

    python -m linemark.net.onnx_import linemark/models/small.onnx --out runs/small_imported.pt
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from linemark.errors import LineMarkError, ModelError

MIN_CORRELATION = 0.999     # an unnamed initializer and the tensor it came from (a probe's values: random)
DEFAULT_TOLERANCE = 1e-3    # largest output difference between the shipped file and the imported weights' export


@dataclass(frozen=True)
class ImportedModel:
    """``model``: the trainable graph (eval mode) holding the shipped weights; ``config``: its NetConfig;
    ``max_abs_diff``: the largest difference between the shipped file's outputs and the re-export's
    (onnxruntime, random inputs); ``folded_norms``: how many batch norms were folded into convs (their statistics
    are identities now); ``unused``: the modules whose tensors no initializer holds (nothing the graph computes
    reads them: they keep the fresh graph's values)."""

    model: torch.nn.Module
    config: object
    max_abs_diff: float
    folded_norms: int
    unused: tuple[str, ...] = ()


def _initializers(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], list[tuple[str, list[str]]]]:
    """An ONNX file's initializers (name -> array) and its nodes (op type, inputs) in order."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load(str(path))
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    nodes = [(n.op_type, list(n.input)) for n in m.graph.node]
    return inits, nodes


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    a = a.astype(np.float64).ravel() - a.mean()
    b = b.astype(np.float64).ravel() - b.mean()
    d = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b) / d if d > 0 else 0.0


def _probe(fused: torch.nn.Module, seed: int) -> None:
    """Random weights (distinct per tensor) and identity batch norms with random biases, in place."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for mod in fused.modules():
            if isinstance(mod, torch.nn.modules.batchnorm._BatchNorm):
                mod.weight.fill_(1.0)
                mod.bias.copy_(torch.randn(mod.bias.shape, generator=g))
                mod.running_mean.zero_()
                mod.running_var.fill_(1.0 - mod.eps)
            else:
                for p in mod.parameters(recurse=False):
                    p.copy_(torch.randn(p.shape, generator=g))


def _export(module: torch.nn.Module, cfg, path: Path) -> None:
    """The graph of :func:`~linemark.net.export.export_onnx` for an inference-form ``module`` (no sidecar)."""
    from linemark.net.export import ExportWrapper, write_graph

    W, H = cfg.fisheye_size
    bh, bw = cfg.bev_size
    write_graph(ExportWrapper(module).eval(), torch.zeros(4, 3, H, W), torch.zeros(1, 3, bh, bw), path)


def import_onnx(onnx_path: str | os.PathLike, tolerance: float = DEFAULT_TOLERANCE, seed: int = 0) -> ImportedModel:
    """The trainable LineMarkNet holding the weights of the shipped file ``onnx_path`` (steps 1-5 of the module
    doc). :class:`ModelError` naming the file when it is missing, has no sidecar, is of a graph this code does not
    export, or when the imported weights do not reproduce it within ``tolerance``."""
    from linemark.net.export import inference_form
    from linemark.net.model import build_model
    from linemark.net.registry import NetConfig
    from linemark.net.sidecar import read_sidecar

    src = Path(onnx_path)
    if not src.is_file():
        raise ModelError(f"{src}: no such model file")
    meta = read_sidecar(src)
    cfg = NetConfig.from_dict(meta.get("config"), str(src))
    model = build_model(cfg).eval()
    fused = inference_form(model)
    _probe(fused, seed)
    shipped, shipped_nodes = _initializers(src)
    with tempfile.TemporaryDirectory() as tmp:
        probe_path = Path(tmp) / "probe.onnx"
        _export(fused, cfg, probe_path)
        probe, probe_nodes = _initializers(probe_path)
    if any(op == "Identity" and inputs and inputs[0] in shipped for op, inputs in shipped_nodes):
        raise ModelError(f"{src}: some of its weights are shared copies of equal tensors (the exporter merges those: "
                         "untrained or partly constant weights); only a trained model's file can be read back")
    if [op for op, _ in probe_nodes] != [op for op, _ in shipped_nodes] or \
            {k: v.shape for k, v in probe.items()} != {k: v.shape for k, v in shipped.items()}:
        raise ModelError(f"{src}: its graph is not the one this code exports for config {cfg.name!r} "
                         "(another version of the model code or of the exporter made it); cannot import it")
    tensors = {k: v for k, v in fused.state_dict().items() if v.dtype.is_floating_point}
    used_by: dict[str, list[tuple[str, int]]] = {}
    for op, inputs in probe_nodes:
        for j, x in enumerate(inputs):
            if x in probe:
                used_by.setdefault(x, []).append((op, j))
    assigned: dict[str, np.ndarray] = {}
    folded: set[str] = set()                        # the batch norms (module prefix) whose conv was folded
    for name, value in probe.items():
        key = name[len("model."):] if name.startswith("model.") else None
        if key in tensors and tuple(tensors[key].shape) == value.shape:
            target, transpose = key, False
        else:
            ops = {op for op, _ in used_by.get(name, [])}
            transpose = ops == {"MatMul"}
            want = value.T if transpose else value
            cands = [k for k, t in tensors.items() if tuple(t.shape) == want.shape and k not in assigned]
            scores = [abs(_corr(tensors[k].numpy(), want)) for k in cands]
            good = [k for k, s in zip(cands, scores, strict=True) if s > MIN_CORRELATION]
            if len(good) != 1:
                raise ModelError(f"{src}: initializer {name!r} ({'x'.join(map(str, value.shape))}) matches "
                                 f"{len(good)} tensors of the graph, not one; cannot import it")
            target = good[0]
            if target.endswith(".bias") and target[:-len(".bias")] + ".running_var" in tensors:
                folded.add(target[:-len(".bias")])
        if target in assigned:
            raise ModelError(f"{src}: two initializers map to {target!r}; cannot import it")
        assigned[target] = shipped[name].T if transpose else shipped[name]
    state = fused.state_dict()
    for k, v in assigned.items():
        state[k] = torch.from_numpy(np.array(v)).to(state[k].dtype)     # (a writable copy)
    for prefix in folded:                          # identity statistics: the folded conv + bias is the function
        state[prefix + ".weight"] = torch.ones_like(state[prefix + ".weight"])
        state[prefix + ".running_mean"] = torch.zeros_like(state[prefix + ".running_mean"])
        eps = fused.get_submodule(prefix).eps
        state[prefix + ".running_var"] = torch.full_like(state[prefix + ".running_var"], 1.0 - eps)
    # tensors without an initializer feed nothing the graph computes (the DLA tree's outer projection when its
    # first subtree computes its own): they keep the fresh graph's values; the reproduction check below covers it
    unused = sorted({k.rsplit(".", 1)[0] for k, v in state.items() if v.dtype.is_floating_point
                     and k not in assigned and not any(k.startswith(p + ".") for p in folded)})
    fused.load_state_dict(state)
    # back to the trainable graph: every tensor but the fused head's has the same name
    out = model.state_dict()
    fused_state = fused.state_dict()
    for k in out:
        if not k.startswith("det_head.") and k.rsplit(".", 1)[0] not in unused:
            out[k] = fused_state[k].clone()
    model.load_state_dict(out)
    if model.det_head is not None:
        fused.det_head.unfuse(model.det_head)
    diff = _reproduces(src, model, cfg, seed)
    if not diff <= tolerance:
        raise ModelError(f"{src}: the imported weights reproduce the file only within {diff:.3g} (tolerance "
                         f"{tolerance:g}); cannot import it")
    return ImportedModel(model.eval(), cfg, diff, len(folded), tuple(unused))


def _reproduces(src: Path, model: torch.nn.Module, cfg, seed: int) -> float:
    """Largest output difference between ``src`` and ``model``'s export (onnxruntime, random normal inputs)."""
    import onnxruntime as ort

    from linemark.net.export import inference_form

    W, H = cfg.fisheye_size
    bh, bw = cfg.bev_size
    rng = np.random.default_rng(seed)
    feeds = {"fisheye": rng.standard_normal((4, 3, H, W), dtype=np.float32),
             "bev": rng.standard_normal((1, 3, bh, bw), dtype=np.float32)}
    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    with tempfile.TemporaryDirectory() as tmp:
        again = Path(tmp) / "again.onnx"
        _export(inference_form(copy.deepcopy(model)), cfg, again)
        a = ort.InferenceSession(str(src), so, providers=["CPUExecutionProvider"]).run(None, feeds)
        b = ort.InferenceSession(str(again), so, providers=["CPUExecutionProvider"]).run(None, feeds)
    return max(float(np.abs(x - y).max()) for x, y in zip(a, b, strict=True))


def write_checkpoint(imported: ImportedModel, out: str | os.PathLike, source: str) -> Path:
    """A training checkpoint of the imported weights (``model``, ``config``; ``folded_norms`` marks batch norms
    without statistics: ``linemark train --init`` then keeps them in eval mode), written atomically."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    torch.save({"model": imported.model.state_dict(), "config": imported.config.to_dict(),
                "folded_norms": imported.folded_norms, "imported_from": source,
                "import_max_abs_diff": imported.max_abs_diff}, tmp)
    os.replace(tmp, out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m linemark.net.onnx_import", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="a LineMarkNet ONNX file with its sidecar JSON (e.g. linemark/models/small.onnx)")
    ap.add_argument("--out", required=True, help="the training checkpoint to write (.pt), for linemark train --init")
    ap.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE,
                    help=f"largest output difference accepted between the file and the import (default {DEFAULT_TOLERANCE:g})")
    a = ap.parse_args(argv)
    torch.set_num_threads(2)
    try:
        imp = import_onnx(a.model, a.tolerance)
        path = write_checkpoint(imp, a.out, str(a.model))
    except LineMarkError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"imported {a.model} ({imp.config.name}): {sum(p.numel() for p in imp.model.parameters())} parameters, "
          f"{imp.folded_norms} batch norms folded (statistics identity: fine-tune with them frozen), "
          f"{len(imp.unused)} unused module(s) left as initialised; "
          f"outputs reproduced within {imp.max_abs_diff:.2g}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

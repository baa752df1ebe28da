"""The contact refiner's second output: how spread its soft-argmax is, an uncertainty per key point.

The refiner (:mod:`linemark.net.model.refiner`) places a key point at the expected cell centre of a softmax over
its stride-4 grid. The same distribution says how sure it is: its **spread**, the root of the summed variances of
the cell centres in x and y (crop pixels, which are camera pixels),

    spread = sqrt(E[x^2] + E[y^2] - E[x]^2 - E[y]^2),   x, y = the cell centres (k + 0.5) * S / G

predicts the refined key point's error: on the seven turning tuning layouts the 1 602 cars with a spread under
5.4 px are 92 % within 0.15 m, the tenth above 13.8 px 48 % (``docs/evaluation.md``, session 34). The pipeline
turns it into each key point's ground variance (``FittingConfig.keypoint_spread_std``,
:func:`linemark.fitting.boundary.parked_cars`).

:func:`add_spread_output` appends the computation to an exported refiner graph as the output ``spread`` (N,)
float32, from the graph's own softmax, leaving ``uv`` as it was. ``train_refiner``'s export applies it, and::

    python -m linemark.net.refiner_spread linemark/models/refiner.onnx

adds it to a refiner exported before it (checked: ``uv`` bit-identical on random crops), then updates the
sidecar's ``onnx_sha256`` and the ``refiner_sha256`` of the calibrations measured with the file (they read
``uv`` alone, which is unchanged). Needs the ``onnx`` package (the train and test extras).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from linemark.errors import LineMarkError, ModelError

SPREAD_OUTPUT = "spread"


def spread_from_grid(p: np.ndarray, crop_px: int) -> np.ndarray:
    """(N, G, G) softmax over the refiner's grid (rows y, columns x; each sums to 1) -> (N,) float64 spread,
    crop pixels (the module doc's formula; the reference for the graph's output)."""
    p = np.asarray(p, np.float64)
    g = p.shape[-1]
    c = (np.arange(g) + 0.5) * (crop_px / g)
    px, py = p.sum(axis=1), p.sum(axis=2)                 # (N, G) over x, over y
    var = (px * c ** 2).sum(1) - (px * c).sum(1) ** 2 + (py * c ** 2).sum(1) - (py * c).sum(1) ** 2
    return np.sqrt(np.maximum(var, 0.0))


def add_spread_output(model, crop_px: int):
    """The ONNX ``model`` (an exported :class:`~linemark.net.model.refiner.ContactRefiner`: one Softmax node over
    the flattened (G, G) grid, axis 1) with the output ``spread`` (N,) float32 added; :class:`ModelError` when the
    graph has no such softmax or has the output already. The model is modified in place and returned."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    g = model.graph
    if any(o.name == SPREAD_OUTPUT for o in g.output):
        raise ModelError(f"the refiner graph has an output {SPREAD_OUTPUT!r} already")
    soft = [n for n in g.node if n.op_type == "Softmax"]
    axis = [a.i for a in soft[0].attribute if a.name == "axis"] if len(soft) == 1 else []
    if len(soft) != 1 or axis != [1]:
        raise ModelError("the refiner graph must have exactly one Softmax node (axis 1, over the flattened grid)")
    grid = crop_px // 4
    c = (np.arange(grid) + 0.5) * (crop_px / grid)
    cx = np.tile(c, grid)                                  # flattened (row, column): index r * G + col
    cy = np.repeat(c, grid)
    p = soft[0].output[0]
    name = "spread/"
    consts = {"xy": np.stack([cx, cy], 1).astype(np.float32), "sq": (cx ** 2 + cy ** 2)[:, None].astype(np.float32),
              "axes": np.array([1], np.int64), "zero": np.zeros(1, np.float32), "flat": np.array([-1], np.int64)}
    g.initializer.extend(numpy_helper.from_array(v, name + k) for k, v in consts.items())
    n = name
    g.node.extend([
        helper.make_node("MatMul", [p, n + "xy"], [n + "mean"], name=n + "mean"),          # (N, 2) E[x], E[y]
        helper.make_node("MatMul", [p, n + "sq"], [n + "e2"], name=n + "e2"),              # (N, 1) E[x^2 + y^2]
        helper.make_node("Mul", [n + "mean", n + "mean"], [n + "m2"], name=n + "m2"),
        helper.make_node("ReduceSum", [n + "m2", n + "axes"], [n + "msum"], name=n + "msum", keepdims=1),
        helper.make_node("Sub", [n + "e2", n + "msum"], [n + "var"], name=n + "var"),
        helper.make_node("Max", [n + "var", n + "zero"], [n + "var0"], name=n + "var0"),
        helper.make_node("Sqrt", [n + "var0"], [n + "sd"], name=n + "sd"),
        helper.make_node("Reshape", [n + "sd", n + "flat"], [SPREAD_OUTPUT], name=n + "out"),
    ])
    g.output.append(helper.make_tensor_value_info(SPREAD_OUTPUT, TensorProto.FLOAT, ["n"]))
    onnx.checker.check_model(model)
    return model


def upgrade(path: Path, seed: int = 0, n: int = 16) -> dict:
    """Add the ``spread`` output to the refiner file ``path`` and update its sidecar (the module doc), atomically;
    returns {"onnx_sha256", "max_uv_diff_px"}. :class:`ModelError` when the file has it already or its ``uv``
    would change."""
    import onnx
    import onnxruntime as ort

    from linemark.fileio import atomic_write_bytes, atomic_write_text
    from linemark.net.keypoint_refiner import read_refiner_sidecar
    from linemark.net.sidecar import file_sha256, sidecar_path

    side = read_refiner_sidecar(path)
    crop = side["crop_px"]
    old_sha = file_sha256(path)
    if side.get("onnx_sha256") != old_sha:
        raise ModelError(f"{sidecar_path(path)}: field 'onnx_sha256' does not match {path}")
    model = add_spread_output(onnx.load(str(path)), crop)
    data = model.SerializeToString()
    x = np.random.default_rng(seed).integers(0, 256, (n, 3, crop, crop)).astype(np.float32)
    before = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(["uv"], {"crops": x})[0]
    after = ort.InferenceSession(data, providers=["CPUExecutionProvider"]).run(["uv", SPREAD_OUTPUT], {"crops": x})
    diff = float(np.abs(after[0] - before).max())
    if diff != 0.0:
        raise ModelError(f"{path}: adding the spread output changed 'uv' by {diff} px; the file is unchanged")
    atomic_write_bytes(path, data)
    sha = file_sha256(path)
    side["onnx_sha256"] = sha
    side["outputs"] = {"uv": ["n", 2], SPREAD_OUTPUT: ["n"]}
    for key in ("keypoints", "contact"):
        if isinstance(side.get(key), dict) and side[key].get("refiner_sha256") == old_sha:
            side[key]["refiner_sha256"] = sha          # measured on 'uv', which is bit-identical
    atomic_write_text(sidecar_path(path), json.dumps(side, indent=1))
    return {"onnx_sha256": sha, "max_uv_diff_px": diff}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m linemark.net.refiner_spread", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("refiner", type=Path, help="the refiner .onnx (its sidecar beside it) to give the spread output")
    a = ap.parse_args(argv)
    try:
        r = upgrade(a.refiner)
    except LineMarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{a.refiner}: output {SPREAD_OUTPUT!r} added ('uv' unchanged); onnx_sha256 {r['onnx_sha256']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Train the contact key-point refiner (:mod:`linemark.net.model.refiner`) and export it to ONNX, in one command::

    python -m linemark.net.train_refiner --out linemark/models/refiner.onnx

1. **data:** the synthetic sequences of a :class:`~linemark.net.data_plan.DataPlan` (``--data-seed``,
   ``--seqs-per-preset``, ``--presets``; never the held-out or tuning seeds), rendered at the cameras' 1280x960
   under ``--data-root`` unless already there (``--render-size``). From every ``--every``-th frame, each parked car's true contact key
   point (``vehicles_2d.contact_uv``) that lies in its view and on the ground within 12 m ahead / behind and 8 m
   to the side gives one sample: a ``STORE_PX`` square of the view around it, the key point in it, and the image
   direction of the ego's lateral axis there (the rig's IPM, by finite differences: ``lateral_dir``);
2. **training:** each step takes ``--batch`` samples, each a ``CROP_PX`` crop of its square whose centre is
   the true key point moved by a random offset (normal, ``--jitter-px`` per axis, clipped at 30 px: the
   network's key points are about 9 px off at the median; a ``--wide-share`` of the crops instead uniform over a
   disc of ``--wide-px``, for the quarter of them 20-40 px off), flipped left-right half the time, with a random gain and offset
   of the brightness. The loss is the smooth-L1 of the error along the lateral direction (the error that moves the
   boundary line) plus a quarter of the smooth-L1 of both components (camera pixels). AdamW, one-cycle
   learning rate, CPU;
3. **validation:** the validation sequences of the plan, with a fixed set of offsets: the lateral error on the
   ground (metres, median, p90, share within 0.1 m) of the cars beside the ego (1.2-6 m to the side, within 8 m
   along), before and after; written to the sidecar's ``training.metrics``;
4. **export:** ONNX (opset 17, a dynamic batch), checked against torch on the validation crops, and the sidecar
   (:func:`~linemark.net.keypoint_refiner.write_refiner_sidecar`). The key-point calibrations the pipeline needs
   are measured afterwards on the tuning layouts (``python -m linemark.eval.keypoints ... --write-sidecar``).

Needs the ``train`` extra (torch). The run is deterministic for a given ``--seed`` and thread count.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from linemark.errors import LineMarkError
from linemark.net.data_plan import EXTRA_PRESETS, PRESET_NAMES, DataPlan, ensure_sequences

STORE_PX = 192          # the stored square around each true key point (room for the crop and its offset)
MAX_JITTER_PX = 30      # the normal offsets are clipped here
MAX_WIDE_PX = (STORE_PX - 96) // 2      # the wide offsets' largest radius (the crop stays inside its square)
SAMPLE_MAX_ALONG_M = 12.0
SAMPLE_MAX_LATERAL_M = 8.0
DEFAULT_PRESETS = PRESET_NAMES + ("yellow", "turns", "end_aisle")


def lateral_dir(rig_camera, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground points and the image direction of the ego's lateral axis at pixels ``uv`` (N, 2) of ``rig_camera``:
    ((N, 2) ground x, y metres, (N, 2) unit (du, dv) of the gradient of the ground y, (N,) its norm, metres of lateral
    ground per pixel along that direction); NaN where the IPM misses the ground."""
    from linemark.geometry.ipm import pixel_to_ground

    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    g0 = pixel_to_ground(rig_camera, uv)[:, :2]
    gu = pixel_to_ground(rig_camera, uv + [1.0, 0.0])[:, :2]
    gv = pixel_to_ground(rig_camera, uv + [0.0, 1.0])[:, :2]
    grad = np.stack([gu[:, 1] - g0[:, 1], gv[:, 1] - g0[:, 1]], axis=1)      # d(ground y) / d(u, v)
    norm = np.linalg.norm(grad, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return g0, grad / norm[:, None], norm


def contact_samples(seq, every: int, store_px: int = STORE_PX) -> dict[str, np.ndarray]:
    """The samples of one sequence (step 1 of the module doc): ``crops`` (N, S, S, 3) uint8, ``target`` (N, 2)
    float32 the true key point in its crop, ``lat`` (N, 2) float32 the lateral direction, ``m_per_px`` (N,) float32,
    ``ground`` (N, 2) float32 ego metres, ``camera`` (N,) int8."""
    from linemark.geometry.rig import CAMERA_ORDER
    from linemark.net.keypoint_refiner import crops_at

    cams = [seq.rig.cameras[c] for c in CAMERA_ORDER]
    out: dict[str, list] = {k: [] for k in ("crops", "target", "lat", "m_per_px", "ground", "camera")}
    for i in range(0, len(seq), every):
        fr = seq[i]
        if fr.gt is None:
            continue
        v = fr.gt.vehicles_2d
        views = fr.images_list()
        uv, cam = v.contact_uv.astype(np.float64), v.camera.astype(np.int64)
        ok = np.isfinite(uv).all(axis=1) & v.parked & (cam >= 0) & (cam < 4)
        for c in range(4):
            k = np.flatnonzero(ok & (cam == c))
            if not len(k):
                continue
            h, w = views[c].shape[:2]
            inside = (uv[k, 0] >= 0) & (uv[k, 0] < w) & (uv[k, 1] >= 0) & (uv[k, 1] < h)
            k = k[inside]
            if not len(k):
                continue
            g, d, mpp = lateral_dir(cams[c], uv[k])
            good = (np.isfinite(d).all(axis=1) & (mpp > 0) & (np.abs(g[:, 0]) < SAMPLE_MAX_ALONG_M)
                    & (np.abs(g[:, 1]) < SAMPLE_MAX_LATERAL_M))
            k, g, d, mpp = k[good], g[good], d[good], mpp[good]
            if not len(k):
                continue
            crops, origin = crops_at(views, uv[k], cam[k], store_px)
            out["crops"].append(crops)
            out["target"].append((uv[k] - origin).astype(np.float32))
            out["lat"].append(d.astype(np.float32))
            out["m_per_px"].append(mpp.astype(np.float32))
            out["ground"].append(g.astype(np.float32))
            out["camera"].append(cam[k].astype(np.int8))
    shapes = {"crops": (0, store_px, store_px, 3), "target": (0, 2), "lat": (0, 2), "m_per_px": (0,), "ground": (0, 2),
              "camera": (0,)}
    return {k: (np.concatenate(vs) if vs else np.zeros(shapes[k], np.float32 if k != "crops" else np.uint8))
            for k, vs in out.items()}


def collect(paths: list[Path], every: int, progress: bool, desc: str) -> dict[str, np.ndarray]:
    from linemark.data.sequence import Sequence

    parts = [contact_samples(Sequence.open(p), every) for p in tqdm(paths, desc=desc, unit="seq", disable=not progress)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def beside(ground: np.ndarray) -> np.ndarray:
    """(N,) bool: the validation's cars, 1.2-6 m to the side and within 8 m along (where the boundary line runs)."""
    return (np.abs(ground[:, 1]) > 1.2) & (np.abs(ground[:, 1]) < 6.0) & (np.abs(ground[:, 0]) < 8.0)


def _offsets(torch, n: int, jitter: float, gen, wide_share: float = 0.0, wide_px: float = 0.0):
    """(n, 2) int64 crop offsets (camera px): normal with std ``jitter`` per axis (clipped at ``MAX_JITTER_PX``),
    and with ``wide_share`` > 0 that share of them uniform over the disc of radius ``wide_px`` instead (the network's
    key points are more than 20 px off for about a quarter of the cars, docs/evaluation.md, session 32)."""
    off = torch.clamp(torch.randn(n, 2, generator=gen) * jitter, -MAX_JITTER_PX, MAX_JITTER_PX)
    if wide_share > 0:
        r = wide_px * torch.sqrt(torch.rand(n, generator=gen))
        phi = 2 * math.pi * torch.rand(n, generator=gen)
        wide = torch.rand(n, generator=gen) < wide_share
        off[wide] = torch.stack([r * torch.cos(phi), r * torch.sin(phi)], 1)[wide]
    return off.round().long()


def _batch(torch, data, idx, crop: int, jitter: float, gen, augment: bool, wide_share: float = 0.0,
           wide_px: float = 0.0):
    """Crops (B, 3, C, C) float32, their true key points (B, 2) and lateral directions (B, 2) for samples ``idx``
    (offsets: :func:`_offsets`)."""
    n = len(idx)
    off = _offsets(torch, n, jitter, gen, wide_share, wide_px)
    c0 = (STORE_PX // 2 - crop // 2) + off                                   # each crop's top-left in its square
    x = torch.stack([data["crops"][int(i), :, int(c0[k, 1]):int(c0[k, 1]) + crop, int(c0[k, 0]):int(c0[k, 0]) + crop]
                     for k, i in enumerate(idx.tolist())]).float()
    y = data["target"][idx] - c0.float()
    lat = data["lat"][idx].clone()
    if augment:
        flip = torch.rand(n, generator=gen) < 0.5
        x[flip] = x[flip].flip(3)
        y[flip, 0] = crop - y[flip, 0]
        lat[flip, 0] = -lat[flip, 0]
        gain = 0.6 + 0.8 * torch.rand(n, 1, 1, 1, generator=gen)
        x = (x * gain + 30.0 * torch.randn(n, 1, 1, 1, generator=gen)).clamp(0, 255)
    return x, y, lat


def validate(torch, model, data, crop: int, jitter: float) -> dict[str, float]:
    """Lateral ground error (m) of the validation's cars beside the ego, from the offset key points and refined."""
    gen = torch.Generator().manual_seed(12345)
    model.eval()
    before, after = [], []
    with torch.no_grad():
        for s in range(0, len(data["target"]), 256):
            idx = torch.arange(s, min(s + 256, len(data["target"])))
            x, y, lat = _batch(torch, data, idx, crop, jitter, gen, augment=False)
            mpp = data["m_per_px"][idx]
            before.append(((crop / 2.0 - y) * lat).sum(1) * mpp)
            after.append(((model(x) - y) * lat).sum(1) * mpp)
    model.train()
    sel = torch.from_numpy(beside(data["ground"].numpy()))
    b, a = torch.cat(before).abs()[sel].numpy(), torch.cat(after).abs()[sel].numpy()

    def stats(e):
        return {"median_m": round(float(np.median(e)), 4), "p90_m": round(float(np.percentile(e, 90)), 4),
                "within_0.1m": round(float((e < 0.1).mean()), 4)}
    return {"cars": int(sel.sum()), "offset": stats(b), "refined": stats(a)}


def export_onnx(torch, model, path: Path, crop: int, check: np.ndarray) -> float:
    """Export ``model`` to ``path`` (opset 17, dynamic batch) and return the largest |ORT - torch| on ``check``
    (N, 3, C, C) float32 (pixels); LineMarkError when over 0.05 px."""
    import io
    import warnings

    import onnxruntime as ort

    model.eval()
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")         # (the TorchScript exporter's deprecation notes; as linemark export)
        torch.onnx.export(model, torch.zeros(1, 3, crop, crop), buf, input_names=["crops"], output_names=["uv"],
                          dynamic_axes={"crops": {0: "n"}, "uv": {0: "n"}}, opset_version=17, dynamo=False,
                          do_constant_folding=True)
    import onnx

    from linemark.net.refiner_spread import SPREAD_OUTPUT, add_spread_output, spread_from_grid

    data = add_spread_output(onnx.load_from_string(buf.getvalue()), crop).SerializeToString()
    sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    with torch.no_grad():
        x = torch.from_numpy(check)
        ref, ref_spread = model(x).numpy(), spread_from_grid(model.grid(x).numpy(), crop)
    got, got_spread = sess.run(["uv", SPREAD_OUTPUT], {"crops": check})
    err = float(max(np.abs(got - ref).max(), np.abs(got_spread - ref_spread).max())) if len(check) else 0.0
    if err > 0.05:
        raise LineMarkError(f"{path}: the exported refiner differs from torch by {err:.3f} px")
    from linemark.fileio import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data)
    return err


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m linemark.net.train_refiner", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="the ONNX file to write (its sidecar goes beside it)")
    ap.add_argument("--data-root", type=Path, default=Path("runs/refiner-data"),
                    help="where the training and validation sequences are (generated when missing)")
    ap.add_argument("--data-seed", type=int, default=5000)
    ap.add_argument("--seqs-per-preset", type=int, default=8)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--val-frames", type=int, default=20)
    ap.add_argument("--render-size", default="1280x960", metavar="WxH",
                    help="the views' size the sequences are rendered at (default 1280x960, the cameras' own)")
    ap.add_argument("--presets", default=",".join(DEFAULT_PRESETS),
                    help=f"comma-separated, of {', '.join(PRESET_NAMES + EXTRA_PRESETS)}")
    ap.add_argument("--every", type=int, default=2, help="every n-th frame of a training sequence gives samples")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--width", type=int, default=48, help="channels of the refiner's stride-4 layers")
    ap.add_argument("--jitter-px", type=float, default=10.0, help="std of the training crops' offsets (camera px)")
    ap.add_argument("--wide-share", type=float, default=0.0,
                    help="the share of training crops offset uniformly within --wide-px instead (default 0)")
    ap.add_argument("--wide-px", type=float, default=float(MAX_WIDE_PX),
                    help=f"the radius of the wide offsets (camera px, at most {MAX_WIDE_PX})")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.out.suffix != ".onnx":
        print(f"error: --out {a.out}: expected a .onnx path", file=sys.stderr)
        return 2
    for name in ("every", "steps", "batch", "seqs_per_preset", "frames", "val_frames", "width", "threads"):
        if getattr(a, name) < 1:
            print(f"error: --{name.replace('_', '-')} must be at least 1, got {getattr(a, name)}", file=sys.stderr)
            return 2
    if not 0.0 <= a.wide_share <= 1.0 or not 0.0 <= a.wide_px <= MAX_WIDE_PX:
        print(f"error: --wide-share must lie in [0, 1] and --wide-px in [0, {MAX_WIDE_PX}], got {a.wide_share} and "
              f"{a.wide_px}", file=sys.stderr)
        return 2
    try:
        import torch
    except ImportError:
        print("error: training needs torch: pip install 'linemark[train]'", file=sys.stderr)
        return 2
    from linemark.net.keypoint_refiner import write_refiner_sidecar
    from linemark.net.model.refiner import CROP_PX, ContactRefiner

    try:
        render = tuple(int(x) for x in a.render_size.lower().split("x"))
        if len(render) != 2 or min(render) < 32:
            raise ValueError
    except ValueError:
        print(f"error: --render-size {a.render_size!r}: expected WxH, e.g. 1280x960", file=sys.stderr)
        return 2
    progress = not a.no_progress
    try:
        plan = DataPlan(data_seed=a.data_seed, seqs_per_preset=a.seqs_per_preset, frames=a.frames,
                        val_frames=a.val_frames, presets=tuple(p for p in a.presets.split(",") if p))
        train_paths = ensure_sequences(plan.train(), a.data_root / "train", image_size=render, progress=progress)
        val_paths = ensure_sequences(plan.val(), a.data_root / "val", image_size=render, progress=progress)
        tr = collect(train_paths, a.every, progress, "samples (train)")
        va = collect(val_paths, 1, progress, "samples (val)")
    except LineMarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if len(tr["target"]) == 0 or len(va["target"]) == 0:
        print(f"error: {a.data_root}: no usable contact key points in the training or validation sequences", file=sys.stderr)
        return 1
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)

    def tensors(d):
        return {"crops": torch.from_numpy(d["crops"]).permute(0, 3, 1, 2).contiguous(),
                "target": torch.from_numpy(d["target"]), "lat": torch.from_numpy(d["lat"]),
                "m_per_px": torch.from_numpy(d["m_per_px"]), "ground": torch.from_numpy(d["ground"])}
    trt, vat = tensors(tr), tensors(va)
    model = ContactRefiner(a.width)
    opt = torch.optim.AdamW(model.parameters(), a.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, a.lr, total_steps=a.steps, pct_start=0.1)
    gen = torch.Generator().manual_seed(a.seed)
    n = len(tr["target"])
    t0 = time.perf_counter()
    bar = tqdm(range(a.steps), desc="train refiner", unit="step", disable=not progress)
    for _ in bar:
        idx = torch.randint(0, n, (a.batch,), generator=gen)
        x, y, lat = _batch(torch, trt, idx, CROP_PX, a.jitter_px, gen, augment=True, wide_share=a.wide_share,
                           wide_px=a.wide_px)
        e = model(x) - y
        loss = (torch.nn.functional.smooth_l1_loss((e * lat).sum(1), torch.zeros(len(e)))
                + 0.25 * torch.nn.functional.smooth_l1_loss(e, torch.zeros_like(e)))
        if not math.isfinite(float(loss.detach())):
            print("error: the training loss is not finite", file=sys.stderr)
            return 1
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
    metrics = validate(torch, model, vat, CROP_PX, a.jitter_px)
    check = _batch(torch, vat, torch.arange(min(64, len(va["target"]))), CROP_PX, a.jitter_px,
                   torch.Generator().manual_seed(1), augment=False)[0].numpy()
    parity = export_onnx(torch, model, a.out, CROP_PX, check)
    opts = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(a).items() if k != "no_progress"}
    training = {"command": "python -m linemark.net.train_refiner " + shlex.join(argv if argv is not None else sys.argv[1:]),
                "options": opts, "samples": {"train": int(n), "val": int(len(va["target"]))},
                "minutes": round((time.perf_counter() - t0) / 60, 1), "onnx_parity_px": parity, "metrics": metrics}
    write_refiner_sidecar(a.out, CROP_PX, training)
    print(f"wrote {a.out} ({a.out.stat().st_size / 1e6:.2f} MB); validation, {metrics['cars']} cars beside the ego, "
          f"lateral error median {metrics['offset']['median_m']:.3f} -> {metrics['refined']['median_m']:.3f} m, "
          f"within 0.1 m {metrics['offset']['within_0.1m']:.0%} -> {metrics['refined']['within_0.1m']:.0%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

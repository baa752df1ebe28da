"""Training loop of LineMarkNet (``linemark train``): time-budgeted, checkpointed, resumable.

One call generates the synthetic data it needs (if absent), caches the stitched BEVs, then trains with
AdamW and a cosine learning rate over the wall-clock budget. Every epoch it validates on held-out
sequences (other seeds) and writes ``ckpt/epoch_NNN.pt`` and ``ckpt/last.pt`` (``ckpt/best.pt`` on the best
validation score, ``ckpt/final.pt`` when the budget ends);
``ckpt/last.pt`` is also refreshed every ``save_every_s``. Running the same command again resumes.
``log.jsonl`` holds one JSON line per log interval and per validation.
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from linemark.errors import ConfigError
from linemark.net.cache import build_cache, sized_cache_root
from linemark.net.data_plan import PRESET_NAMES, RENDER_SIZE, DataPlan, ensure_sequences
from linemark.net.dataset import LineMarkDataset, collate
from linemark.net.losses import DEFAULT_CLASS_WEIGHTS, DEFAULT_CONTACT_WEIGHT, linemark_loss
from linemark.net.metrics import DetMeter, SegMeter, eval_ignore
from linemark.net.model import build_model, count_parameters
from linemark.net.postprocess import decode_centernet
from linemark.net.registry import NetConfig, get_config


@dataclass(frozen=True)
class TrainOptions:
    """Options of one run (the CLI maps onto these). ``steps``: optimisation steps (the learning-rate
    schedule runs over them, so a run is reproducible on any machine that finishes them); ``minutes``: a
    wall-clock cap; when the clock would end the run first, the schedule follows the clock from then on
    (``max(step / steps, elapsed / budget)``), so the model is annealed either way (with ``steps`` 0, the
    schedule runs over the wall clock alone)."""

    config: str = "small"
    out: str = "runs/small"
    minutes: float = 55.0
    steps: int = 0
    data_seed: int = 1000
    batch: int = 2
    lr: float = 2e-3
    weight_decay: float = 1e-4
    tasks: tuple[str, ...] = ("seg", "det")
    presets: tuple[str, ...] = PRESET_NAMES  # the training mix (data_plan.ALL_PRESETS); the default: the five
    seqs_per_preset: int = 8
    frames: int = 50
    val_frames: int = 20
    threads: int = 2
    seed: int = 0
    save_every_s: float = 300.0
    log_every: int = 50
    data_root: str | None = None  # default: <out>/data
    render_size: tuple[int, int] = RENDER_SIZE  # (W, H) of the rendered views the data is generated at
    channels_last: bool = False  # NHWC weights and inputs: the same model, ~14 % less time per step (session 8)
    contact_weight: float = DEFAULT_CONTACT_WEIGHT  # weight of the contact key point's L1 in the loss
    contact_heatmap: bool = False  # the config with the contact key point heatmap (NetConfig.contact_heatmap)
    contact_own_conv: bool = False  # ... on its own 3x3 conv (NetConfig.contact_own_conv)
    contact_detach: bool = False  # ... which does not train the shared features (NetConfig.contact_detach)
    seg_loss: str = "dice"  # the segmentation's region term beside the CE (losses.SEG_LOSSES)
    class_weights: tuple[float, ...] = DEFAULT_CLASS_WEIGHTS  # CE weights of background, parking, lane, median
    box_iou_weight: float = 0.0  # weight of the boxes' GIoU term (losses.box_giou_loss); 0: L1s only
    init: str | None = None  # a checkpoint (or a shipped ONNX file) whose model weights the run starts from (a
                             # fine-tune); the optimiser, step and schedule start afresh. A run that resumes from its
                             # own last.pt ignores it
    freeze_bn: bool = False  # batch norms in eval mode throughout (implied by an --init with folded batch norms)


def schedule_frac(step: int, steps: int, elapsed_s: float, budget_s: float) -> float:
    """Progress through the learning-rate schedule in [0, 1]: the step budget's, or the clock's when the
    clock would end the run first (a slower or busier machine than planned still ends annealed, at fewer
    steps); with ``steps`` 0 the clock's alone."""
    clock = elapsed_s / budget_s
    return min(1.0, max(step / steps, clock) if steps else clock)


def _lr_at(frac: float, base: float, warmup: float = 0.03) -> float:
    if frac < warmup:
        return base * (0.1 + 0.9 * frac / warmup)
    t = min(1.0, (frac - warmup) / (1 - warmup))
    return base * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * t)))


def model_inputs(batch: dict[str, torch.Tensor], channels_last: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """(fisheye [B*4, 3, Hs, Ws], bev [B, 3, Hb, Wb]) of a collated batch, in NHWC memory order with
    ``channels_last`` (same values and shapes: only the strides differ)."""
    fi, be = batch["fisheye"], batch["bev"]
    if channels_last:
        fi, be = fi.contiguous(memory_format=torch.channels_last), be.contiguous(memory_format=torch.channels_last)
    return fi, be


@torch.no_grad()
def validate(model: torch.nn.Module, ds: LineMarkDataset, batch: int = 2) -> dict[str, float]:
    """Per-class IoU, mean line IoU and AP/AR@0.7 of ``model`` on ``ds`` (no augmentation); ``model``'s modules
    are left in the modes they had."""
    modes = {m: m.training for m in model.modules()}
    model.eval()
    seg, det = SegMeter(), DetMeter()
    cfg: NetConfig = ds.config
    for k0 in range(0, len(ds), batch):
        idx = list(range(k0, min(len(ds), k0 + batch)))
        b = collate([ds[k] for k in idx])
        out = model(b["fisheye"], b["bev"])
        if "seg" in out:
            lab = out["seg"].argmax(1).numpy()
            for j in range(len(idx)):
                seg.add(lab[j], b["mask"][j].numpy())
        if "hm" in out:
            hm = torch.sigmoid(out["hm"]).numpy()
            off, wh = out["off"].numpy(), out["wh"].numpy()
            for j, k in enumerate(idx):
                sl = slice(4 * j, 4 * j + 4)
                d = decode_centernet(hm[sl], off[sl], wh[sl], cfg.det_stride, score_threshold=0.05,
                                     image_wh=cfg.fisheye_size)
                ci, i = ds.index[k]
                gb, gc, go = ds.caches[ci].frame_boxes(i)
                det.add(d.boxes_xyxy, d.scores, d.camera, gb, gc, eval_ignore(gb, go, cfg.fisheye_size[1]))
    for m, mode in modes.items():      # back to the caller's modes (frozen batch norms stay frozen)
        m.train(mode)
    res: dict[str, float] = {}
    if "seg" in cfg.tasks:
        iou = seg.iou()
        res.update({f"iou_{n}": float(iou[c]) for c, n in enumerate(("background", "parking", "lane", "median"))})
        res["miou_lines"] = float(np.nanmean(iou[1:]))
    if "det" in cfg.tasks:
        res["ap70"], res["ar70"] = det.ap_ar()
    score = [res[k] for k in ("miou_lines", "ap70") if k in res and np.isfinite(res[k])]
    res["score"] = float(np.mean(score)) if score else 0.0
    return res


def _save(path: Path, state: dict) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def prepare_datasets(opts: TrainOptions, cfg: NetConfig, progress: bool = True):
    out = Path(opts.out)
    data_root = Path(opts.data_root) if opts.data_root else out / "data"
    plan = DataPlan(opts.data_seed, opts.seqs_per_preset, opts.frames, opts.val_frames, tuple(opts.presets))
    caches = {}
    for split, specs in (("train", plan.train()), ("val", plan.val())):
        dirs = ensure_sequences(specs, data_root / split, image_size=tuple(opts.render_size), progress=progress)
        caches[split] = [build_cache(d, sized_cache_root(data_root / "cache", cfg.fisheye_size, cfg.bev_size) / split / d.name,
                                   cfg.fisheye_size, cfg.bev_size, progress)
                         for d in dirs]
    train_ds = LineMarkDataset(caches["train"], cfg, augment=True, seed=opts.seed)
    val_ds = LineMarkDataset(caches["val"], cfg, augment=False)
    return train_ds, val_ds


def train(opts: TrainOptions, progress: bool = True) -> dict:
    """Run (or resume) training; returns the last validation metrics."""
    torch.set_num_threads(opts.threads)
    torch.manual_seed(opts.seed)
    cfg = get_config(opts.config).with_tasks(opts.tasks)
    if opts.contact_heatmap or opts.contact_own_conv or opts.contact_detach:
        cfg = replace(cfg, contact_heatmap=True, contact_own_conv=bool(opts.contact_own_conv or opts.contact_detach),
                      contact_detach=bool(opts.contact_detach))
    if opts.batch < 1 or opts.minutes <= 0:
        raise ConfigError(f"train: fields 'batch' ({opts.batch}) and 'minutes' ({opts.minutes}) must be positive")
    if opts.init and not (Path(opts.out) / "ckpt" / "last.pt").is_file():
        _, folded = _init_weights(opts.init, cfg)     # a bad --init fails now, not after the data are generated
        if folded and not opts.freeze_bn:
            print(f"{opts.init}: its batch norms were folded by the export (no statistics): training with them "
                  "frozen (freeze_bn)", file=sys.stderr)
            opts = replace(opts, freeze_bn=True)
    train_ds, val_ds = prepare_datasets(opts, cfg, progress)
    return fit(opts, cfg, train_ds, val_ds, progress)


def _init_weights(path: str, cfg: NetConfig) -> tuple[dict, bool]:
    """(the model weights of ``path`` for a run of ``cfg``, whether its batch norms were folded: no statistics, so
    they must stay frozen). ``path``: a training checkpoint, or an ONNX file with its sidecar (the shipped model, read
    back by :func:`linemark.net.onnx_import.import_onnx`). :class:`ConfigError` naming the file and field when it is
    missing, unreadable or of another graph."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: field 'init': no such checkpoint")
    if p.suffix == ".onnx":
        from linemark.errors import ModelError
        try:
            st = p.stat()
            imp = _imported(str(p.resolve()), st.st_mtime_ns, st.st_size)
        except ModelError as exc:
            raise ConfigError(f"field 'init': {exc}") from None
        if not cfg.weights_fit(imp.config):
            raise ConfigError(f"{p}: field 'config' (its sidecar's): the model's graph ({imp.config.name!r}) is not "
                              f"this run's ({cfg.name!r} with its options)")
        return imp.model.state_dict(), imp.folded_norms > 0
    try:
        ck = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as exc:      # (a truncated or foreign file: torch raises many kinds)
        raise ConfigError(f"{p}: field 'init': not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or not isinstance(ck.get("model"), dict):
        raise ConfigError(f"{p}: field 'model' is missing: not a linemark training checkpoint")
    theirs = ck.get("config")
    if isinstance(theirs, dict) and not cfg.weights_fit(NetConfig.from_dict(theirs, str(p))):
        raise ConfigError(f"{p}: field 'config': the checkpoint's graph ({theirs.get('name')!r}) is not this run's "
                          f"({cfg.name!r} with its options)")
    return ck["model"], bool(ck.get("folded_norms"))


@functools.lru_cache(maxsize=2)
def _imported(path: str, mtime_ns: int, size: int):
    """:func:`~linemark.net.onnx_import.import_onnx` once per version of a file (``train`` checks ``--init`` before
    generating the data and ``fit`` loads it: one import of 7 s, not two). The weights are read-only to callers
    (``load_state_dict`` copies them)."""
    from linemark.net.onnx_import import import_onnx

    return import_onnx(path)


def set_train_mode(model: torch.nn.Module, freeze_bn: bool) -> None:
    """``model.train()``, with every batch norm back in eval mode when ``freeze_bn`` (their running statistics
    fixed and used, as at inference; their affine weights still train)."""
    model.train()
    if freeze_bn:
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.eval()


def fit(opts: TrainOptions, cfg: NetConfig, train_ds: LineMarkDataset, val_ds: LineMarkDataset,
        progress: bool = True) -> dict:
    """The optimisation itself on given datasets (resumes from ``<out>/ckpt/last.pt`` if present)."""
    torch.set_num_threads(opts.threads)
    out = Path(opts.out)
    (out / "ckpt").mkdir(parents=True, exist_ok=True)
    model = build_model(cfg)
    if opts.channels_last:
        model = model.to(memory_format=torch.channels_last)
    optim = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    state = {"epoch": 0, "step": 0, "elapsed_s": 0.0, "best": -1.0}
    last = out / "ckpt" / "last.pt"
    if opts.init and not last.is_file():
        weights, folded = _init_weights(opts.init, cfg)
        if folded and not opts.freeze_bn:
            raise ConfigError(f"{opts.init}: field 'init': its batch norms were folded by the export; train it with "
                              "freeze_bn (--freeze-bn)")
        model.load_state_dict(weights)
    if last.is_file():
        ck = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        optim.load_state_dict(ck["optim"])
        state = ck["state"]
        train_ds.rng = np.random.default_rng(opts.seed + 7919 * (state["step"] + 1))
        torch.manual_seed(opts.seed + state["step"])
    budget = opts.minutes * 60.0
    (out / "train_options.json").write_text(json.dumps(asdict(opts), indent=1))
    logf = open(out / "log.jsonl", "a")

    def log(d: dict) -> None:
        logf.write(json.dumps(d) + "\n")
        logf.flush()

    log({"event": "start", "params": count_parameters(model), "train_frames": len(train_ds),
         "val_frames": len(val_ds), **state})

    def checkpoint(path: Path, metrics: dict | None = None) -> None:
        _save(path, {"model": model.state_dict(), "optim": optim.state_dict(), "state": dict(state),
                     "config": cfg.to_dict(), "options": asdict(opts), "metrics": metrics})

    set_train_mode(model, opts.freeze_bn)
    metrics: dict = {}
    t_start = time.monotonic() - state["elapsed_s"]
    last_save = time.monotonic()
    done = state["elapsed_s"] >= budget or bool(opts.steps and state["step"] >= opts.steps)
    bar = (tqdm(total=opts.steps, initial=state["step"], unit="step", desc=f"train {cfg.name}", disable=not progress)
           if opts.steps else
           tqdm(total=int(budget), initial=int(state["elapsed_s"]), unit="s", desc=f"train {cfg.name}",
                disable=not progress))
    while not done:
        loader = DataLoader(train_ds, batch_size=opts.batch, shuffle=True, collate_fn=collate, drop_last=True,
                            generator=torch.Generator().manual_seed(opts.seed + state["epoch"]))
        run_loss, n_loss = 0.0, 0
        for batch in loader:
            elapsed = time.monotonic() - t_start
            if elapsed >= budget or (opts.steps and state["step"] >= opts.steps):
                done = True
                break
            frac = schedule_frac(state["step"], opts.steps, elapsed, budget)
            for g in optim.param_groups:
                g["lr"] = _lr_at(frac, opts.lr)
            out_d = model(*model_inputs(batch, opts.channels_last))
            loss, parts = linemark_loss(out_d, batch, contact_weight=opts.contact_weight, seg_loss=opts.seg_loss,
                                        class_weights=tuple(opts.class_weights),
                                        box_iou_weight=opts.box_iou_weight)
            optim.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            optim.step()
            state["step"] += 1
            run_loss += float(loss.detach())
            n_loss += 1
            state["elapsed_s"] = time.monotonic() - t_start
            bar.n = state["step"] if opts.steps else int(min(budget, state["elapsed_s"]))
            bar.set_postfix(loss=f"{run_loss / n_loss:.3f}", ep=state["epoch"], step=state["step"])
            if state["step"] % opts.log_every == 0:
                log({"event": "train", "step": state["step"], "epoch": state["epoch"], "t": round(state["elapsed_s"], 1),
                     "lr": optim.param_groups[0]["lr"], "loss": run_loss / n_loss, **parts})
                run_loss, n_loss = 0.0, 0
            if time.monotonic() - last_save > opts.save_every_s:
                checkpoint(last)
                last_save = time.monotonic()
        if opts.steps and state["step"] >= opts.steps:
            done = True
        if not done:
            state["epoch"] += 1
        metrics = validate(model, val_ds, opts.batch)
        state["elapsed_s"] = time.monotonic() - t_start
        log({"event": "val", "epoch": state["epoch"], "step": state["step"], "t": round(state["elapsed_s"], 1), **metrics})
        if metrics["score"] > state["best"]:
            state["best"] = metrics["score"]
            checkpoint(out / "ckpt" / "best.pt", metrics)
        checkpoint(last, metrics)
        # a full epoch gets its own file; the budget ending mid-epoch gives final.pt
        checkpoint(out / "ckpt" / (f"epoch_{state['epoch']:03d}.pt" if not done else "final.pt"), metrics)
        last_save = time.monotonic()
    bar.close()
    log({"event": "done", **state, **metrics})
    logf.close()
    return metrics


def options_with(opts: TrainOptions, **kw) -> TrainOptions:
    return replace(opts, **kw)

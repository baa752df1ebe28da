"""Evaluation of an exported model with the onnxruntime runtime on held-out synthetic sequences.

``python -m linemark.net.evaluate --model linemark/models/small.onnx`` generates the
test sequences of :func:`linemark.net.data_plan.test_plan` (seeds never trained on; 16 x 30 frames per preset)
if absent, caches their stitched BEVs and prints/writes per-preset IoU per line class, vehicle AP/AR at IoU 0.7 and the
ground-contact key point error of the boxes at the operating threshold 0.3, in network input pixels
(protocol in :mod:`linemark.net.metrics`). Torch-free.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from linemark.fileio import atomic_write_text
from linemark.net.cache import NetCache, build_cache, sized_cache_root
from linemark.net.data_plan import (
    EXTRA_PRESETS,
    PRESET_NAMES,
    RENDER_SIZE,
    ensure_sequences,
    network_bev_spec,
    sized_root,
    test_plan,
)
from linemark.net.metrics import BoxFitMeter, ContactMeter, DetMeter, SegMeter, bootstrap_iou_std, eval_ignore
from linemark.net.runtime import LineMarkRuntime

CLASS_NAMES = ("background", "parking", "lane", "median")

# BEV regions of the line IoU breakdown, by the pixel centre's ego position (x forward, y left, metres).
# The side cameras resolve 12 cm of lateral paint width as 1.7 px at |y| = 5 m and 0.8 px at 7 m (640x480
# views, beside the ego); the front camera 12 cm along x as 0.9 px at x = 6 m, 0.4 px at 8 m.
REGIONS: dict[str, tuple[str, float, float]] = {
    "|y| < 3 m": ("y", 0.0, 3.0), "3 <= |y| < 5 m": ("y", 3.0, 5.0), "|y| >= 5 m": ("y", 5.0, np.inf),
    "|x| < 6 m": ("x", 0.0, 6.0), "|x| >= 6 m": ("x", 6.0, np.inf),
}


def region_masks(bev_shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """(H, W) bool mask of every :data:`REGIONS` entry on the network BEV of ``bev_shape`` (H, W)."""
    grid = network_bev_spec(bev_shape).pixel_grid_ego()
    axis = {"x": np.abs(grid[..., 0]), "y": np.abs(grid[..., 1])}
    return {name: (axis[a] >= lo) & (axis[a] < hi) for name, (a, lo, hi) in REGIONS.items()}


def evaluate_caches(rt: LineMarkRuntime, caches: list[NetCache], det_threshold: float = 0.05,
                    progress: bool = True) -> dict[str, float]:
    """Metrics of ``rt`` over every frame of ``caches`` (IoU per class, AP/AR@0.7, timings)."""
    seg, det, det_op, kp = SegMeter(), DetMeter(0.7), DetMeter(0.7), ContactMeter()
    det50 = DetMeter(0.5)   # the same boxes at IoU 0.5: how much of the loss at 0.7 is localisation
    fit = BoxFitMeter(0.5)  # ... and how loose the found boxes are (operating threshold 0.3)
    regions = region_masks(rt.bev_shape)
    seg_region = {name: SegMeter() for name in regions}
    t_inf = []
    per_seq = []         # each sequence's confusion: the bootstrap's unit
    for c in caches:
        before = seg.confusion.copy()
        for i in tqdm(range(len(c)), desc=f"eval {c.root.name}", disable=not progress, leave=False):
            out = rt.infer(list(np.asarray(c.fisheye[i])), np.asarray(c.bev[i]), score_threshold=det_threshold)
            t_inf.append(out.timings_ms["inference"])
            lab, gt = out.masks.labels, np.asarray(c.mask[i])
            seg.add(lab, gt)
            for name, sel in regions.items():
                seg_region[name].add(lab[sel], gt[sel])
            gb, gc, go = c.frame_boxes(i)
            ign = eval_ignore(gb, go, c.fisheye.shape[2])
            v = out.vehicles
            det.add(v.boxes_xyxy, v.scores, v.camera, gb, gc, ign)
            det50.add(v.boxes_xyxy, v.scores, v.camera, gb, gc, ign)
            keep = v.scores >= 0.3
            det_op.add(v.boxes_xyxy[keep], v.scores[keep], v.camera[keep], gb, gc, ign)
            fit.add(v.boxes_xyxy[keep], v.scores[keep], v.camera[keep], gb, gc, ign)
            kp.add(v.boxes_xyxy[keep], v.scores[keep], v.camera[keep], v.contact_uv[keep], gb, gc, c.frame_contacts(i))
        per_seq.append(seg.confusion - before)
    iou, prec, rec = seg.iou(), seg.precision(), seg.recall()
    res = {f"iou_{n}": float(iou[k]) for k, n in enumerate(CLASS_NAMES)}
    # how far the pooled IoU could move on another set of as many sequences (bootstrap over the sequences)
    boot = bootstrap_iou_std(np.array(per_seq)) if per_seq else np.full(len(CLASS_NAMES), np.nan)
    res.update({f"iou_{n}_boot_std": float(boot[k]) for k, n in enumerate(CLASS_NAMES)})
    res["sequences"] = len(caches)
    res.update({f"precision_{n}": float(prec[k]) for k, n in enumerate(CLASS_NAMES)})
    res.update({f"recall_{n}": float(rec[k]) for k, n in enumerate(CLASS_NAMES)})
    # the line IoU by BEV region, with each region's share of the labelled pixels of the class
    res["iou_by_region"] = {
        name: {n: {"iou": float(m.iou()[k]), "label_share": float(m.confusion[k].sum() / max(seg.confusion[k].sum(), 1))}
               for k, n in enumerate(CLASS_NAMES) if k > 0}
        for name, m in seg_region.items()}
    # rows: labelled class, columns: predicted class, fractions of the row's pixels
    res["confusion"] = {g: {q: float(x) for q, x in zip(CLASS_NAMES, row, strict=True)}
                        for g, row in zip(CLASS_NAMES, seg.confusion_fractions(), strict=True)}
    res["ap70"], res["ar70"] = det.ap_ar()
    res["ap50"], res["ar50"] = det50.ap_ar()
    res.update({f"boxfit_{k}": v for k, v in fit.summary(0.7).items()})
    res["ar70_at_0.3"] = det_op.ap_ar()[1]
    res["gt_vehicles"] = det.num_gt
    # the key points at the operating threshold, in network input pixels
    res.update({f"contact_{k}_px" if k != "n" else "contact_pairs": v for k, v in kp.summary().items()})
    res["frames"] = int(sum(len(c) for c in caches))
    res["inference_ms_median"] = float(np.median(t_inf)) if t_inf else float("nan")
    return res


TEST_SEQS = 16  # per preset. Single 30-frame sequences range from AP@0.7 0.34 to 0.77 (session 15) and from parking
# IoU 0.52 to 0.84 (session 17), whose two halves of 8 differed by 0.06: 16 since session 18 (8 before)


def evaluate_presets(rt: LineMarkRuntime, root: Path, presets: tuple[str, ...] = PRESET_NAMES, seqs: int = TEST_SEQS,
                     frames: int = 30, progress: bool = True,
                     render_size: tuple[int, int] = RENDER_SIZE) -> dict[str, dict[str, float]]:
    """Per-preset metrics on the held-out test plan (generated under ``root`` if absent, its views rendered at
    ``render_size`` (W, H); a root holding another size is regenerated, so keep one root per size)."""
    by_preset: dict[str, list[NetCache]] = defaultdict(list)
    for s in test_plan(presets, seqs, frames):
        d = ensure_sequences([s], root / "seq", image_size=render_size, progress=progress)[0]
        by_preset[s.preset].append(build_cache(d, sized_cache_root(root / "cache", rt.input_size, rt.bev_shape) / d.name, rt.input_size,
                                                  rt.bev_shape, progress))
    return {p: {**evaluate_caches(rt, cs, progress=progress), "render_size": list(render_size)}
            for p, cs in by_preset.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="ONNX model (default: the shipped small)")
    ap.add_argument("--root", default=None,
                    help="where the test sequences and caches live (default runs/test for 640x480 views, "
                         "runs/test-WxH for other sizes)")
    ap.add_argument("--seqs", type=int, default=TEST_SEQS,
                    help=f"test sequences per preset (default {TEST_SEQS}: 480 frames per preset; sessions 15-17 used the "
                         "first 8 of them, sessions 1-14 the first 2, too few to rank two models)")
    ap.add_argument("--frames", type=int, default=30, help="frames per test sequence")
    ap.add_argument("--presets", default=",".join(PRESET_NAMES),
                    help=f"comma-separated presets (default: the five evaluated ones; also: {', '.join(EXTRA_PRESETS)})")
    ap.add_argument("--render-size", default=None, metavar="WxH",
                    help="camera image size of the test sequences (default: the size the model's training data "
                         "was rendered at, from its sidecar; 640x480 for older models; 1280x960 is the paper's)")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--no-contact-snap", action="store_true",
                    help="a model with the contact heatmap: keep the regressed key points (ablation)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")
    ap.add_argument("--no-calibration", action="store_true",
                    help="the plain argmax, without the class weights of the model's calibration (ablation)")
    args = ap.parse_args()
    presets = tuple(x.strip() for x in args.presets.split(",") if x.strip())
    try:
        test_plan(presets)      # the one check of the preset names, before the model loads
    except ValueError as exc:
        ap.error(f"--presets: {exc}")
    from linemark.commands.generate import parse_size
    from linemark.errors import ConfigError
    try:
        render_size = parse_size(args.render_size, "--render-size") if args.render_size else None
    except ConfigError as exc:
        ap.error(str(exc))
    rt = LineMarkRuntime.load(args.model)
    render_size = render_size or rt.training_render_size
    root = Path(args.root) if args.root else sized_root("runs/test", render_size)
    rt.snap_contacts = not args.no_contact_snap
    rt.calibrated = rt.calibration is not None and not args.no_calibration
    print(f"segmentation argmax: {'class weights ' + ', '.join(f'{w:g}' for w in rt.class_weights) if rt.class_weights else 'plain'}")
    print(f"test views rendered at {render_size[0]}x{render_size[1]} ({root})")
    from linemark.errors import LineMarkError
    try:
        res = evaluate_presets(rt, root, presets, args.seqs, args.frames, progress=not args.no_progress,
                               render_size=render_size)
    except LineMarkError as exc:       # e.g. a root holding test views of another size
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    for p, r in res.items():
        print(f"{p:>13}: IoU parking {r['iou_parking']:.3f} lane {r['iou_lane']:.3f} median {r['iou_median']:.3f} "
              f"(+- {r['iou_parking_boot_std']:.3f} / {r['iou_lane_boot_std']:.3f} / {r['iou_median_boot_std']:.3f} over "
              f"{r['sequences']} sequences) | "
              f"AP70 {r['ap70']:.3f} AR70 {r['ar70']:.3f} (AP50 {r['ap50']:.3f} AR50 {r['ar50']:.3f}, AR@0.3 {r['ar70_at_0.3']:.3f}, {r['gt_vehicles']} cars, "
              f"{r['frames']} frames) | contact key point error {r['contact_err_median_px']:.2f} px median "
              f"(p90 {r['contact_err_p90_px']:.2f}, bias {r['contact_du_median_px']:+.2f}, {r['contact_dv_median_px']:+.2f})")
        pr = ", ".join(f"{n} {r[f'precision_{n}']:.3f}/{r[f'recall_{n}']:.3f}" for n in CLASS_NAMES[1:])
        conf = [f"{g} as {q} {x:.3f}" for g in CLASS_NAMES[1:] for q, x in r["confusion"][g].items()
                if q != g and x >= 0.01]
        print(f"{'':>15}boxes paired at IoU 0.5 (score >= 0.3): {r['boxfit_n']}, median IoU "
              f"{r['boxfit_iou_median']:.3f}, {100 * r['boxfit_frac_at']:.1f} % reach 0.7; |edge error| median "
              f"{r['boxfit_edge_mae_median']:.2f} px; size bias w {100 * r['boxfit_w_bias']:+.1f} % "
              f"h {100 * r['boxfit_h_bias']:+.1f} %")
        print(f"{'':>15}pixel precision/recall: {pr}" + (f"; confusions >= 1 %: {', '.join(conf)}" if conf else ""))
        reg = "; ".join(f"{name} " + " ".join(
            "-" if not np.isfinite(v["iou"]) else f"{v['iou']:.2f} ({100 * v['label_share']:.0f} %)"
            for v in r["iou_by_region"][name].values()) for name in REGIONS)
        print(f"{'':>15}IoU parking/lane/median by region (share of the labels): {reg}")
    if args.json:
        atomic_write_text(args.json, json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

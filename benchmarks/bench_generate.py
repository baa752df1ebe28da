"""Benchmark ``linemark generate`` and measure ground-truth consistency (issue 3).

    python benchmarks/bench_generate.py [--frames 30] [--sizes 1280x960,256x192] [--workers N] [--consistency]

Prints per size: world build seconds, frames/s (render + encode + write, all cameras), CPU seconds
per frame; with ``--consistency`` also the GT-line offsets (stitched BEV and fisheye views) and the
box-vs-silhouette IoUs of a few frames. Targets: >= 5 frames/s at 4x1280x960, >= 30 at 4x256x192.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

from linemark.data.consistency import (
    alone_silhouette_boxes,
    bev_line_offsets,
    box_iou_vs_silhouette,
    fisheye_line_offsets,
    iou_xyxy,
)
from linemark.data.presets import get_preset
from linemark.data.scene import SyntheticScene
from linemark.data.synth import default_workers, generate_sequence_with_summary
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER


def bench_size(size: tuple[int, int], frames: int, workers: int, preset: str) -> None:
    spec = BevSpec() if size[0] >= 640 else BevSpec().scaled_to(240, 192)
    with tempfile.TemporaryDirectory() as tmp:
        s = generate_sequence_with_summary(Path(tmp) / "seq", frames, 0, preset, size, spec, progress=False,
                                           workers=workers)
    cores = os.cpu_count() or 1
    print(f"{size[0]}x{size[1]} x4 cameras, mask {spec.width_px}x{spec.height_px}, {frames} frames, {workers} "
          f"worker(s): world build {s.build_s:.1f} s; {s.fps:.1f} frames/s wall (render {s.render_s:.1f} s, "
          f"write {s.write_s:.1f} s); {s.cpu_ms_per_frame:.0f} ms CPU per frame -> "
          f"{cores * 1000 / s.cpu_ms_per_frame:.1f} frames/s on {cores} idle cores; load average "
          f"{os.getloadavg()[0]:.1f}")


def consistency(size: tuple[int, int], preset: str, frames=(0, 15, 30)) -> None:
    spec = BevSpec()
    sc = SyntheticScene(get_preset(preset), 0, max(frames) + 1, size, spec)
    from linemark.geometry.stitch import Stitcher

    st = Stitcher(sc.rig, spec)
    bev, fish, iou_alone, iou_clear, enc = [], {c: [] for c in CAMERA_ORDER}, [], [], []
    for i in frames:
        f = sc.render(i)
        bev.append(bev_line_offsets(st.stitch([f.images[c] for c in CAMERA_ORDER]), f.gt, spec))
        for c in CAMERA_ORDER:
            fish[c].append(fisheye_line_offsets(f.images[c], f.ids[c], sc.luts[c].floor_mask, sc.rig[c], f.gt))
        ref = alone_silhouette_boxes(f.gt, f.faces, sc.luts, f.T_world_ego)
        iou_alone.append(iou_xyxy(f.gt.vehicles_2d.boxes_xyxy, ref))
        iou, e = box_iou_vs_silhouette(f.gt, f.ids)
        iou_clear.append(iou[f.gt.occlusion == 0])
        enc.append(e)
    b = np.concatenate(bev)
    print(f"consistency at {size[0]}x{size[1]} ({preset}, frames {frames}), BEV {spec.width_px}x{spec.height_px} "
          f"@ {spec.m_per_px} m/px:")
    print(f"  stitched BEV: {len(b)} samples, mean offset {b.mean():+.3f} px, median |offset| "
          f"{np.median(np.abs(b)):.3f} px, 90th pct {np.percentile(np.abs(b), 90):.3f} px")
    for c, parts in fish.items():
        o = np.concatenate(parts)
        print(f"  fisheye {c.value:5s}: {len(o)} samples, mean {o.mean():+.3f} px, median |offset| "
              f"{np.median(np.abs(o)):.3f} px, 90th pct {np.percentile(np.abs(o), 90):.3f} px")
    ia, ic, en = np.concatenate(iou_alone), np.concatenate(iou_clear), np.concatenate(enc)
    print(f"  boxes: {len(ia)}; IoU vs silhouette rendered alone: min {ia.min():.3f}, share >= 0.95: "
          f"{(ia >= 0.95).mean():.3f}; unoccluded ({len(ic)}) IoU vs in-frame silhouette: min {ic.min():.3f}; "
          f"visible pixels inside their box: {en.mean():.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--sizes", default="1280x960,256x192")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--consistency", action="store_true", help="also measure GT consistency (640x480 and 1280x960)")
    args = ap.parse_args()
    workers = args.workers or default_workers()
    for text in args.sizes.split(","):
        w, h = (int(v) for v in text.lower().split("x"))
        bench_size((w, h), args.frames, workers, args.preset)
    if args.consistency:
        for size in ((640, 480), (1280, 960)):
            consistency(size, args.preset)


if __name__ == "__main__":
    main()

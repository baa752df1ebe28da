"""Run the network on the real surround-view sets in ``shared/realdata`` (stitch, then infer) and save
overlays for inspection: ``<out>/real_<set>.png`` = the four views with vehicle boxes | the stitched BEV
| the BEV with the predicted line classes painted over it (parking white-red, lane green, median magenta).

``python -m linemark.net.real_frames --out runs/real``. Torch-free. Views also show the predicted
ground-contact key points (blue dots).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from linemark.data.frame_io import read_image
from linemark.geometry.bev import BevSpec
from linemark.geometry.importers import import_rig
from linemark.geometry.rig import CAMERA_ORDER
from linemark.geometry.stitch import Stitcher
from linemark.net.preprocess import resize_for_network
from linemark.net.runtime import LineMarkRuntime, NetOutputs
from linemark.paths import realdata_dir

COLOURS = {1: (255, 40, 40), 2: (40, 255, 40), 3: (255, 0, 255)}


def infer_real_set(rt: LineMarkRuntime, folder: Path) -> tuple[list[np.ndarray], np.ndarray, NetOutputs]:
    """Import the rig of ``folder``, stitch its sample frame as the pipeline does (the default 600x480
    BevSpec at full resolution, then :func:`resize_for_network`) and infer."""
    ir = import_rig(folder)
    images = [read_image(ir.images[c]) for c in CAMERA_ORDER]
    bev = resize_for_network(Stitcher(ir.rig, BevSpec()).stitch(images), rt.bev_shape)
    return images, bev, rt.infer(images, bev, score_threshold=0.3)


def overlay(images: list[np.ndarray], bev: np.ndarray, out: NetOutputs, scale: int = 1) -> np.ndarray:
    """One RGB panel (see module docstring)."""
    views = []
    for k, im in enumerate(images):
        v = cv2.resize(im, (320, int(round(320 * im.shape[0] / im.shape[1]))), interpolation=cv2.INTER_AREA)
        s = v.shape[1] / im.shape[1]
        sel = out.vehicles.camera == k
        for b, sc, kp in zip(out.vehicles.boxes_xyxy[sel] * s, out.vehicles.scores[sel],
                             out.vehicles.contact_uv[sel] * s, strict=False):
            cv2.rectangle(v, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 255, 0), 2)
            if np.all(np.isfinite(kp)):
                cv2.circle(v, (int(kp[0]), int(kp[1])), 3, (255, 0, 0), -1)
            cv2.putText(v, f"{sc:.2f}", (int(b[0]), max(10, int(b[1]) - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 0), 1)
        views.append(v)
    h = max(v.shape[0] for v in views)
    views = [np.pad(v, ((0, h - v.shape[0]), (0, 0), (0, 0))) for v in views]
    grid = np.concatenate([np.concatenate(views[:2], 1), np.concatenate(views[2:], 1)], 0)
    ov = bev.copy()
    for c, col in COLOURS.items():
        ov[out.masks.labels == c] = col
    big = [cv2.resize(x, (x.shape[1] * scale, x.shape[0] * scale), interpolation=cv2.INTER_NEAREST) for x in (bev, ov)]
    right = np.concatenate(big, 1)
    H = max(grid.shape[0], right.shape[0])
    pad = lambda x: np.pad(x, ((0, H - x.shape[0]), (0, 0), (0, 0)))  # noqa: E731
    return np.concatenate([pad(grid), pad(right)], 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="ONNX model (default: the shipped small)")
    ap.add_argument("--out", default="runs/real", help="folder for real_<set>.png (default runs/real)")
    args = ap.parse_args()
    rt = LineMarkRuntime.load(args.model)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = {}
    for folder in sorted(p for p in realdata_dir().iterdir() if p.is_dir()):
        images, bev, out = infer_real_set(rt, folder)
        panel = overlay(images, bev, out)
        cv2.imwrite(str(out_dir / f"real_{folder.name}.png"), cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
        frac = {n: float((out.masks.labels == c).mean()) for c, n in ((1, "parking"), (2, "lane"), (3, "median"))}
        summary[folder.name] = {"line_pixel_fraction": frac, "vehicles": int(len(out.vehicles)),
                                "per_camera": np.bincount(out.vehicles.camera, minlength=4).tolist()}
        print(folder.name, json.dumps(summary[folder.name]))
    (out_dir / "real_summary.json").write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

"""``linemark stitch``: four fisheye frames -> one BEV image.

    linemark stitch --rig rig.json [--size WxH] [--m-per-px M | --source-bev] FRONT REAR LEFT RIGHT --out bev.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from linemark.errors import ConfigError, ImageError
from linemark.fileio import atomic_write_bytes
from linemark.geometry.bev import BevSpec
from linemark.geometry.importers import native_bev
from linemark.geometry.rig import CAMERA_ORDER, Rig
from linemark.geometry.stitch import Stitcher


def parse_size(text: str) -> tuple[int, int]:
    """'480x600' -> (480, 600) as (width, height); ConfigError otherwise."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size: expected WIDTHxHEIGHT (e.g. 480x600), got '{text}'") from None
    if w <= 0 or h <= 0:
        raise ConfigError(f"--size: width and height must be positive, got '{text}'")
    return w, h


def read_rgb(path: str | Path, what: str) -> np.ndarray:
    """Read an image file as RGB uint8 (H, W, 3); ImageError naming the file and the argument."""
    p = Path(path)
    if not p.is_file():
        raise ImageError(f"{p}: file not found ({what} image)")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise ImageError(f"{p}: not a readable image ({what} image)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "stitch", help="stitch four fisheye frames into one BEV image",
        description="Stitch one frame of the four cameras (given in the order front, rear, left, right) into a "
        "bird's-eye view through the rig's lookup table. The default BEV is 480x600 (W x H) at 0.03 m/px.",
    )
    p.add_argument("--rig", required=True, metavar="RIG_JSON", help="rig.json (see 'linemark rig import')")
    p.add_argument("--size", default="480x600", metavar="WxH", help="BEV size, width x height (default 480x600)")
    p.add_argument("--m-per-px", type=float, default=0.03, metavar="M", help="metres per BEV pixel (default 0.03)")
    p.add_argument("--source-bev", action="store_true",
                   help="use the BEV layout of the imported source (e.g. 1200x1600 at 0.01 m/px for neozhaoliang)")
    for cam in CAMERA_ORDER:
        p.add_argument(cam.value, metavar=cam.value.upper(), help=f"{cam.value} camera image")
    p.add_argument("--out", required=True, metavar="BEV_PNG", help="output image (PNG)")
    return p


def run(args: argparse.Namespace) -> int:
    rig = Rig.load(args.rig)
    if args.source_bev:
        spec = native_bev(rig)
        if spec is None:
            raise ConfigError(f"{args.rig}: field 'source.bev' is missing; --source-bev needs an imported rig")
    else:
        w, h = parse_size(args.size)
        if not (np.isfinite(args.m_per_px) and args.m_per_px > 0):
            raise ConfigError(f"--m-per-px: must be a positive number, got {args.m_per_px}")
        spec = BevSpec(height_px=h, width_px=w, m_per_px=args.m_per_px)
    images = {}
    for cam in CAMERA_ORDER:
        path = getattr(args, cam.value)
        img = read_rgb(path, cam.value)
        w, h = rig[cam].image_size
        if img.shape[:2] != (h, w):
            raise ImageError(f"{path}: size is {img.shape[1]}x{img.shape[0]}, camera '{cam.value}' of "
                             f"{args.rig} expects {w}x{h}")
        images[cam] = img
    stitcher = Stitcher(rig, spec)
    bev = stitcher.stitch(images)
    if not stitcher.coverage.any():
        raise ConfigError(f"{args.rig}: no camera sees any pixel of the {spec.width_px}x{spec.height_px} BEV")
    ok, buf = cv2.imencode(Path(args.out).suffix or ".png", cv2.cvtColor(bev, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ImageError(f"{args.out}: cannot encode an image with this file extension")
    atomic_write_bytes(args.out, buf.tobytes())
    print(f"wrote {args.out} ({spec.width_px}x{spec.height_px} at {spec.m_per_px:g} m/px, "
          f"{100 * stitcher.coverage.mean():.0f}% covered)")
    return 0

"""Network-ready cache of a sequence: fisheye frames, their stitched BEV, the BEV mask and the boxes.

The BEV input of the network is the stitched BEV of the fisheye frames (not a ground-truth render), so
that training sees what inference on real data sees. Stitching once per sequence keeps the training step
cheap. A cache is a folder of ``.npy`` files (memory-mapped on read) plus ``cache.json``::

    fisheye.npy (N, 4, Hs, Ws, 3) uint8   bev.npy (N, Hb, Wb, 3) uint8   mask.npy (N, Hb, Wb) uint8
    boxes.npy (M, 4) float32 XYXY at (Ws, Hs)   box_meta.npy (M, 3) float32 (frame, camera, occlusion)

Torch-free (numpy + cv2): the evaluation uses it too.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from linemark.errors import SequenceError
from linemark.fileio import atomic_write_text
from linemark.geometry.rig import CAMERA_ORDER

CACHE_FORMAT = "linemark.netcache"
CACHE_VERSION = 1


@dataclass
class NetCache:
    """A loaded cache (arrays memory-mapped). ``boxes``/``box_meta`` index frames through column 0."""

    root: Path
    fisheye: np.ndarray
    bev: np.ndarray
    mask: np.ndarray
    boxes: np.ndarray
    box_meta: np.ndarray
    meta: dict

    def __len__(self) -> int:
        return len(self.fisheye)

    def frame_boxes(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(boxes (K, 4), camera (K,) int, occlusion (K,)) of frame ``i``."""
        sel = self.box_meta[:, 0] == i
        return self.boxes[sel], self.box_meta[sel, 1].astype(np.int64), self.box_meta[sel, 2]


def build_cache(seq_dir: str | os.PathLike, cache_dir: str | os.PathLike, fisheye_size: tuple[int, int],
                bev_size: tuple[int, int], progress: bool = True) -> NetCache:
    """Stitch every frame of the sequence at ``seq_dir`` into ``cache_dir`` (skipped if already complete).

    ``fisheye_size`` (W, H) of the network input; ``bev_size`` (H, W): the BEV is stitched at the
    sequence's BEV extent scaled to this size; masks of another size are resized (nearest).
    """
    from linemark.data.sequence import Sequence  # sibling module being written in parallel
    from linemark.geometry.stitch import Stitcher

    cache_dir = Path(cache_dir)
    if (cache_dir / "cache.json").is_file():
        c = load_cache(cache_dir)
        if tuple(c.meta["fisheye_size"]) == tuple(fisheye_size) and tuple(c.meta["bev_size"]) == tuple(bev_size):
            return c
    seq = Sequence.open(seq_dir)
    if not seq.has_ground_truth:
        raise SequenceError(f"{seq_dir}: sequence.json field 'has_ground_truth' is false; training needs ground truth")
    W, H = fisheye_size
    bh, bw = bev_size
    rig = seq.rig if tuple(seq.image_size) == (W, H) else seq.rig.scaled((W, H))
    spec = seq.bev_spec if seq.bev_spec.shape == (bh, bw) else seq.bev_spec.scaled_to(bh, bw)
    stitcher = Stitcher(rig, spec)
    frames = seq.intact_frames
    n = len(frames)
    cache_dir.mkdir(parents=True, exist_ok=True)
    fish = np.lib.format.open_memmap(cache_dir / "fisheye.npy", "w+", np.uint8, (n, 4, H, W, 3))
    bev = np.lib.format.open_memmap(cache_dir / "bev.npy", "w+", np.uint8, (n, bh, bw, 3))
    mask = np.lib.format.open_memmap(cache_dir / "mask.npy", "w+", np.uint8, (n, bh, bw))
    boxes, meta = [], []
    sx, sy = W / seq.image_size[0], H / seq.image_size[1]
    for k, i in enumerate(tqdm(frames, desc=f"cache {Path(seq_dir).name}", disable=not progress, leave=False)):
        fr = seq[i]
        imgs = fr.images_list()
        if (W, H) != tuple(seq.image_size):
            imgs = [cv2.resize(im, (W, H), interpolation=cv2.INTER_AREA) for im in imgs]
        fish[k] = np.stack(imgs)
        bev[k] = stitcher.stitch(imgs)
        m = fr.gt.bev_mask
        mask[k] = m if m.shape == (bh, bw) else cv2.resize(m, (bw, bh), interpolation=cv2.INTER_NEAREST)
        vb = fr.gt.vehicles_2d
        if len(vb):
            boxes.append(vb.boxes_xyxy * np.array([sx, sy, sx, sy], np.float32))
            meta.append(np.stack([np.full(len(vb), k), vb.camera, fr.gt.occlusion], 1).astype(np.float32))
    fish.flush(), bev.flush(), mask.flush()
    np.save(cache_dir / "boxes.npy", np.concatenate(boxes) if boxes else np.zeros((0, 4), np.float32))
    np.save(cache_dir / "box_meta.npy", np.concatenate(meta) if meta else np.zeros((0, 3), np.float32))
    info = {"format": CACHE_FORMAT, "version": CACHE_VERSION, "source": Path(seq_dir).name, "frames": n,
            "fisheye_size": [W, H], "bev_size": [bh, bw], "preset": seq.meta.get("preset"),
            "seed": seq.meta.get("seed"), "camera_order": [c.value for c in CAMERA_ORDER],
            "m_per_px": spec.m_per_px}
    atomic_write_text(cache_dir / "cache.json", json.dumps(info, indent=1))
    return load_cache(cache_dir)


def load_cache(cache_dir: str | os.PathLike) -> NetCache:
    root = Path(cache_dir)
    p = root / "cache.json"
    try:
        meta = json.loads(p.read_text())
    except (FileNotFoundError, json.JSONDecodeError) as exc:
        raise SequenceError(f"{p}: not a network cache ({exc})") from None
    if meta.get("format") != CACHE_FORMAT or meta.get("version") != CACHE_VERSION:
        raise SequenceError(f"{p}: field 'format'/'version' is not {CACHE_FORMAT} v{CACHE_VERSION}")
    arr = {k: np.load(root / f"{k}.npy", mmap_mode="r") for k in ("fisheye", "bev", "mask")}
    return NetCache(root, arr["fisheye"], arr["bev"], arr["mask"], np.load(root / "boxes.npy"),
                    np.load(root / "box_meta.npy"), meta)

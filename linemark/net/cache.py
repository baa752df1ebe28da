"""Network-ready cache of a sequence: fisheye frames, their stitched BEV, the BEV mask and the boxes.

The BEV input of the network is the stitched BEV of the fisheye frames (not a ground-truth render), so
that training sees what inference on real data sees. Stitching once per sequence keeps the training step
cheap. A cache is a folder of ``.npy`` files (memory-mapped on read) plus ``cache.json``::

    fisheye.npy (N, 4, Hs, Ws, 3) uint8   bev.npy (N, Hb, Wb, 3) uint8   mask.npy (N, Hb, Wb) uint8
    boxes.npy (M, 4) float32 XYXY at (Ws, Hs)   box_meta.npy (M, 3) float32 (frame, camera, occlusion)
    contact.npy (M, 2) float32 ground-contact key points at (Ws, Hs), NaN where unknown

The BEV is prepared exactly as at inference (:func:`resize_for_network`): stitched at the sequence's own
BevSpec from the full-resolution views, then area-resized to the network's BEV size. The label mask at
the network size keeps a line class where it covers >= ``LABEL_MIN_COVER`` of a pixel's area; line
pixels that the stitched BEV shows covered by a vehicle (the camera's ray meets the car's 3D box first)
are ``IGNORE`` (255): not trained, not scored.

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

from linemark.data.visibility import PaintVisibility
from linemark.errors import SequenceError
from linemark.fileio import atomic_write_text
from linemark.geometry.rig import CAMERA_ORDER
from linemark.net.preprocess import resize_for_network

CACHE_FORMAT = "linemark.netcache"
CACHE_VERSION = 2
LABEL_MIN_COVER = 0.3
IGNORE = 255  # label of line pixels hidden behind a vehicle in the stitched BEV (neither class nor background)


@dataclass
class NetCache:
    """A loaded cache (arrays memory-mapped). ``boxes``/``box_meta`` index frames through column 0."""

    root: Path
    fisheye: np.ndarray
    bev: np.ndarray
    mask: np.ndarray
    boxes: np.ndarray
    box_meta: np.ndarray
    contact: np.ndarray
    meta: dict

    def __len__(self) -> int:
        return len(self.fisheye)

    def frame_boxes(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(boxes (K, 4), camera (K,) int, occlusion (K,)) of frame ``i``."""
        sel = self.box_meta[:, 0] == i
        return self.boxes[sel], self.box_meta[sel, 1].astype(np.int64), self.box_meta[sel, 2]

    def frame_contacts(self, i: int) -> np.ndarray:
        """(K, 2) contact key points of frame ``i``'s boxes (same order as :meth:`frame_boxes`)."""
        return self.contact[self.box_meta[:, 0] == i]


def network_labels(mask: np.ndarray, bev_size: tuple[int, int], num_classes: int = 4,
                   min_cover: float = LABEL_MIN_COVER) -> np.ndarray:
    """(H, W) class mask -> (bev_size) labels: per output pixel the line class with the largest covered
    area fraction, if that fraction is >= ``min_cover``; background otherwise."""
    bh, bw = bev_size
    if mask.shape == (bh, bw):
        return mask
    frac = np.stack([cv2.resize((mask == c).astype(np.float32), (bw, bh), interpolation=cv2.INTER_AREA)
                     for c in range(1, num_classes)])
    best = frac.argmax(0)
    return np.where(frac.max(0) >= min_cover, best + 1, 0).astype(np.uint8)


def sized_cache_root(root: str | os.PathLike, fisheye_size: tuple[int, int], bev_size: tuple[int, int]) -> Path:
    """The folder under ``root`` for the caches of one network input size (``fisheye_size`` (W, H), ``bev_size``
    (H, W)): ``root/views<W>x<H>-bev<H>x<W>``. Models of two input sizes evaluated or trained in turn on the
    same sequences each keep their own caches instead of rebuilding each other's."""
    (W, H), (bh, bw) = fisheye_size, bev_size
    return Path(root) / f"views{int(W)}x{int(H)}-bev{int(bh)}x{int(bw)}"


def build_cache(seq_dir: str | os.PathLike, cache_dir: str | os.PathLike, fisheye_size: tuple[int, int],
                bev_size: tuple[int, int], progress: bool = True) -> NetCache:
    """Stitch every frame of the sequence at ``seq_dir`` into ``cache_dir`` (skipped if already complete).

    ``fisheye_size`` (W, H) of the network input (views area-resized); ``bev_size`` (H, W) of the
    network BEV (see :func:`resize_for_network`, :func:`network_labels`).
    """
    from linemark.data.sequence import Sequence  # sibling module being written in parallel
    from linemark.geometry.stitch import Stitcher

    cache_dir = Path(cache_dir)
    if (cache_dir / "cache.json").is_file():
        try:
            c = load_cache(cache_dir)
        except SequenceError:   # an older cache format: rebuilt below
            c = None
        if c is not None and tuple(c.meta["fisheye_size"]) == tuple(fisheye_size) and tuple(c.meta["bev_size"]) == tuple(bev_size):
            return c
    seq = Sequence.open(seq_dir)
    if not seq.has_ground_truth:
        raise SequenceError(f"{seq_dir}: sequence.json field 'has_ground_truth' is false; training needs ground truth")
    W, H = fisheye_size
    bh, bw = bev_size
    stitcher = Stitcher(seq.rig, seq.bev_spec)   # full resolution, as the pipeline stitches
    net_spec = seq.bev_spec.scaled_to(bh, bw)
    visibility = PaintVisibility(seq.rig, net_spec)   # paint the stitched BEV shows covered by a car
    frames = seq.intact_frames
    n = len(frames)
    cache_dir.mkdir(parents=True, exist_ok=True)
    fish = np.lib.format.open_memmap(cache_dir / "fisheye.npy", "w+", np.uint8, (n, 4, H, W, 3))
    bev = np.lib.format.open_memmap(cache_dir / "bev.npy", "w+", np.uint8, (n, bh, bw, 3))
    mask = np.lib.format.open_memmap(cache_dir / "mask.npy", "w+", np.uint8, (n, bh, bw))
    boxes, meta, contact = [], [], []
    sx, sy = W / seq.image_size[0], H / seq.image_size[1]
    for k, i in enumerate(tqdm(frames, desc=f"cache {Path(seq_dir).name}", disable=not progress, leave=False)):
        fr = seq[i]
        full = fr.images_list()
        bev[k] = resize_for_network(stitcher.stitch(full), (bh, bw))
        imgs = [resize_for_network(im, (H, W)) for im in full]
        fish[k] = np.stack(imgs)
        lab = network_labels(fr.gt.bev_mask, (bh, bw))
        lab[visibility.hidden(lab, fr.gt.vehicles_3d)] = IGNORE
        mask[k] = lab
        vb = fr.gt.vehicles_2d
        if len(vb):
            boxes.append(vb.boxes_xyxy * np.array([sx, sy, sx, sy], np.float32))
            contact.append(vb.contact_uv * np.array([sx, sy], np.float32))
            meta.append(np.stack([np.full(len(vb), k), vb.camera, fr.gt.occlusion], 1).astype(np.float32))
    fish.flush(), bev.flush(), mask.flush()
    np.save(cache_dir / "boxes.npy", np.concatenate(boxes) if boxes else np.zeros((0, 4), np.float32))
    np.save(cache_dir / "box_meta.npy", np.concatenate(meta) if meta else np.zeros((0, 3), np.float32))
    np.save(cache_dir / "contact.npy", np.concatenate(contact) if contact else np.zeros((0, 2), np.float32))
    info = {"format": CACHE_FORMAT, "version": CACHE_VERSION, "source": Path(seq_dir).name, "frames": n,
            "fisheye_size": [W, H], "bev_size": [bh, bw], "preset": seq.meta.get("preset"),
            "seed": seq.meta.get("seed"), "camera_order": [c.value for c in CAMERA_ORDER],
            "m_per_px": seq.bev_spec.m_per_px * seq.bev_spec.height_px / bh}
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
                    np.load(root / "box_meta.npy"), np.load(root / "contact.npy"), meta)

"""Fixtures of the network tests: a tiny hand-made network cache (no generator needed)."""

from __future__ import annotations

import json
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads: no busy-wait on a shared machine

import cv2
import numpy as np
import pytest

from linemark.net.cache import CACHE_FORMAT, CACHE_VERSION, load_cache
from linemark.net.registry import get_config


def make_fake_cache(root, n: int = 6, config: str = "nano", seed: int = 0):
    """A cache of ``n`` frames: white/yellow stripes on grey in the BEV (with the matching mask) and one
    bright 'car' rectangle per view with its box. Enough for a network to start learning."""
    cfg = get_config(config)
    W, H = cfg.fisheye_size
    bh, bw = cfg.bev_size
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    fish = np.zeros((n, 4, H, W, 3), np.uint8)
    bev = np.zeros((n, bh, bw, 3), np.uint8)
    mask = np.zeros((n, bh, bw), np.uint8)
    boxes, meta, contact = [], [], []
    for i in range(n):
        bev[i] = 90 + rng.integers(0, 20)
        for cls in (1, 2, 3):
            u = int(rng.integers(4, bw - 8))
            cv2.line(mask[i], (u, 0), (u + int(rng.integers(-10, 10)), bh - 1), cls, 3)
        for cls, col in ((1, (230, 230, 230)), (2, (230, 200, 40)), (3, (250, 250, 70))):
            bev[i][mask[i] == cls] = col
        for v in range(4):
            fish[i, v] = 70 + rng.integers(0, 30)
            x0, y0 = int(rng.integers(0, W // 2)), int(rng.integers(0, H // 2))
            x1, y1 = x0 + int(rng.integers(W // 6, W // 2)), y0 + int(rng.integers(H // 6, H // 2))
            cv2.rectangle(fish[i, v], (x0, y0), (x1 - 1, y1 - 1), (200, 40, 40), -1)
            boxes.append([x0, y0, x1, y1])
            contact.append([(x0 + x1) / 2, y1] if v != 1 else [np.nan, np.nan])   # rear view: unknown
            meta.append([i, v, 0.0])
    for k, a in (("fisheye", fish), ("bev", bev), ("mask", mask)):
        np.save(root / f"{k}.npy", a)
    np.save(root / "boxes.npy", np.asarray(boxes, np.float32))
    np.save(root / "box_meta.npy", np.asarray(meta, np.float32))
    np.save(root / "contact.npy", np.asarray(contact, np.float32))
    (root / "cache.json").write_text(json.dumps({
        "format": CACHE_FORMAT, "version": CACHE_VERSION, "frames": n, "fisheye_size": [W, H], "bev_size": [bh, bw]}))
    return load_cache(root)


@pytest.fixture(scope="session")
def fake_cache(tmp_path_factory):
    return make_fake_cache(tmp_path_factory.mktemp("netcache") / "c0")

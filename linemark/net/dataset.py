"""Torch dataset over network caches (:mod:`linemark.net.cache`) with augmentation and CenterNet targets.

A sample is one frame: ``fisheye [4, 3, Hs, Ws]``, ``bev [3, Hb, Wb]`` (normalised), ``mask [Hb, Wb]``
long, and the detection targets ``hm/off/wh/reg_mask [4, *, Hs/4, Ws/4]``. :func:`collate` stacks a
batch of B frames into the network's layout (views frame-major: ``[B*4, ...]``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from linemark.net.augment import mirror, photometric
from linemark.net.cache import NetCache
from linemark.net.preprocess import to_network
from linemark.net.registry import NetConfig
from linemark.net.targets import centernet_targets


class LineMarkDataset(Dataset):
    """Frames of several caches. ``augment``: mirror + photometric (training); off for validation."""

    def __init__(self, caches: list[NetCache], config: NetConfig, augment: bool = False, seed: int = 0,
                 max_occlusion: float = 0.7, min_height_frac: float = 1 / 24) -> None:
        self.caches = caches
        self.config = config
        self.augment = augment
        self.max_occlusion = max_occlusion
        self.min_height_frac = min_height_frac
        self.index = [(ci, i) for ci, c in enumerate(caches) for i in range(len(c))]
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        ci, i = self.index[k]
        c = self.caches[ci]
        fish, bev, mask = np.asarray(c.fisheye[i]), np.asarray(c.bev[i]), np.asarray(c.mask[i])
        boxes, cams, occ = c.frame_boxes(i)
        contact = c.frame_contacts(i)
        # mostly hidden or tiny (far) cars are ignore regions, neither positives nor negatives
        ignore = (occ > self.max_occlusion) | (boxes[:, 3] - boxes[:, 1] < self.min_height_frac * fish.shape[1])
        if self.augment:
            if self.rng.random() < 0.5:
                fish, bev, mask, boxes, cams, contact = mirror(fish, bev, mask, boxes, cams, contact)
            fish, bev = photometric(fish, bev, self.rng)
        cfg = self.config
        W, H = cfg.fisheye_size
        s = cfg.det_stride
        t = centernet_targets(boxes, cams, (H // s, W // s), s, ignore=ignore, contact_uv=contact)
        out = {"fisheye": torch.from_numpy(to_network(fish, cfg.mean, cfg.std)),
               "bev": torch.from_numpy(to_network(bev, cfg.mean, cfg.std)),
               "mask": torch.from_numpy(mask.astype(np.int64))}
        out.update({k2: torch.from_numpy(v) for k2, v in t.items()})
        return out


def collate(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack B samples; per-view tensors are flattened to ``[B*4, ...]``."""
    out = {}
    for k in samples[0]:
        x = torch.stack([s[k] for s in samples])
        if k in ("fisheye", "hm", "off", "wh", "reg_mask", "hm_ignore", "kp", "kp_mask", "kp_hm", "kp_off", "kp_reg_mask"):
            x = x.reshape(-1, *x.shape[2:])
        out[k] = x
    return out

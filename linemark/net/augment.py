"""Photometric and mirror augmentation of one training sample (numpy; paper-agnostic, for sim-to-real).

The same global photometric change (brightness, contrast, gamma, per-channel colour gain) goes to the
four views and their stitched BEV, so the two inputs stay consistent; each view also gets a small
exposure jitter of its own (real rigs do not share auto-exposure), then noise and blur. The mirror
flips the world about the ego x axis: front/rear images flip horizontally, left and right swap (and
flip), the BEV and its mask flip left-right.
"""

from __future__ import annotations

import cv2
import numpy as np

LEFT, RIGHT = 2, 3  # CAMERA_ORDER indices


def mirror(fisheye: np.ndarray, bev: np.ndarray, mask: np.ndarray, boxes: np.ndarray, cams: np.ndarray,
           contact: np.ndarray | None = None):
    """Mirror a sample: fisheye (4, H, W, 3), bev (Hb, Wb, 3), mask (Hb, Wb), boxes (K, 4) XYXY, cams (K,),
    contact key points (K, 2) (returned as a sixth item when given)."""
    W = fisheye.shape[2]
    f = fisheye[:, :, ::-1]
    f = f[[0, 1, RIGHT, LEFT]]
    b = boxes.copy()
    b[:, 0], b[:, 2] = W - boxes[:, 2], W - boxes[:, 0]
    c = cams.copy()
    c[cams == LEFT], c[cams == RIGHT] = RIGHT, LEFT
    res = (np.ascontiguousarray(f), np.ascontiguousarray(bev[:, ::-1]), np.ascontiguousarray(mask[:, ::-1]), b, c)
    if contact is None:
        return res
    k = np.asarray(contact, np.float32).copy()
    k[:, 0] = W - k[:, 0]
    return (*res, k)


def _lut(rng: np.random.Generator, strength: float) -> np.ndarray:
    """(3, 256) uint8 per-channel tone curve: contrast, brightness, gamma, colour gain."""
    x = np.arange(256, dtype=np.float32) / 255.0
    contrast = rng.uniform(1 - 0.35 * strength, 1 + 0.35 * strength)
    bright = rng.uniform(-0.2, 0.2) * strength
    gamma = np.exp(rng.uniform(-0.5, 0.5) * strength)
    gains = rng.uniform(1 - 0.15 * strength, 1 + 0.15 * strength, size=3)
    y = np.clip((x - 0.5) * contrast + 0.5 + bright, 0, 1) ** gamma
    return np.clip(np.rint(255 * y[None] * gains[:, None]), 0, 255).astype(np.uint8)


def _apply_lut(img: np.ndarray, lut: np.ndarray) -> np.ndarray:
    out = np.empty_like(img)
    for ch in range(3):
        out[..., ch] = lut[ch][img[..., ch]]
    return out


def _noise_blur(img: np.ndarray, rng: np.random.Generator, sigma: float, blur: float) -> np.ndarray:
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if sigma > 0:
        n = rng.normal(0, sigma, size=img.shape).astype(np.float32)
        img = np.clip(img.astype(np.float32) + n, 0, 255).astype(np.uint8)
    return img


def photometric(fisheye: np.ndarray, bev: np.ndarray, rng: np.random.Generator,
                strength: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Augment (4, H, W, 3) views and the (Hb, Wb, 3) BEV consistently; returns new uint8 arrays."""
    lut = _lut(rng, strength)
    bev_o = _apply_lut(bev, lut)
    views = []
    for v in fisheye:
        ev = np.exp(rng.uniform(-0.15, 0.15) * strength)
        view_lut = np.clip(np.rint(lut.astype(np.float32) * ev), 0, 255).astype(np.uint8)
        views.append(_apply_lut(v, view_lut))
    fish_o = np.stack(views)
    sigma = rng.uniform(0, 6) * strength if rng.random() < 0.7 else 0.0
    blur = rng.uniform(0.4, 1.2) * strength if rng.random() < 0.3 else 0.0
    fish_o = np.stack([_noise_blur(v, rng, sigma, blur) for v in fish_o])
    bev_o = _noise_blur(bev_o, rng, sigma * 0.7, blur)
    if rng.random() < 0.1 * strength:  # grey cameras exist
        fish_o = np.repeat(fish_o.mean(-1, keepdims=True).astype(np.uint8), 3, -1)
        bev_o = np.repeat(bev_o.mean(-1, keepdims=True).astype(np.uint8), 3, -1)
    return fish_o, bev_o

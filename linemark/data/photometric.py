"""Camera effects turning rendered radiance into an 8-bit RGB frame.

In order: vignetting, auto-exposure (per camera, smoothed over frames, with jitter), white balance
(per sequence and camera, slowly drifting) and a tone curve (one per-channel 8-bit table), the lens
rim (dark barrel outside the image circle), optical blur, and sensor noise (a pre-drawn bank read at
a random offset, for speed).
JPEG compression happens when the frame is written.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from linemark.data.presets import SynthConfig

TARGET_MEAN = {"day": 0.46, "dim": 0.38, "night": 0.26}


@dataclass
class CameraEffects:
    """Per-camera effects. ``vignette`` (H, W) float32 is the per-pixel gain (lens vignetting times
    any light gain fixed to the camera, e.g. the ego's shadow and headlights). ``rng`` draws the per-sequence look (white balance, noise bank); each frame
    passes its own generator to :meth:`apply`, so frames are independent (renderable in parallel)."""

    cfg: SynthConfig
    size: tuple[int, int]
    valid: np.ndarray
    vignette: np.ndarray
    rng: np.random.Generator
    wb: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = self.cfg
        self.wb = (1.0 + self.rng.normal(0, c.wb_jitter, 3)).astype(np.float32)
        if c.lighting == "night":
            self.wb *= np.array([1.06, 1.0, 0.88], np.float32)  # sodium-ish cast
        w, h = self.size
        self._pad = 32
        noise = self.rng.standard_normal((h + self._pad, w + self._pad, 3), dtype=np.float32) * c.noise_sigma
        self._noise = np.clip(np.round(noise), -127, 127).astype(np.int16)
        dist = cv2.distanceTransform((~self.valid).astype(np.uint8), cv2.DIST_L2, 3)
        ring = np.exp(-dist / max(2.0, 0.01 * w))
        rim = (255 * (0.02 + 0.08 * ring) * (~self.valid)).astype(np.uint8)
        self._rim = np.repeat(rim[..., None], 3, axis=2)
        # per-pixel gain x 64 (vignette x floor light gain; up to ~4 at night under the headlights)
        vig = np.clip(self.vignette * self.valid * 64, 0, 255).astype(np.uint8)
        self._vig = np.repeat(vig[..., None], 3, axis=2)
        self._sample_mask = self.valid[::8, ::8]
        self._sample_gain = self.vignette[::8, ::8][self._sample_mask].astype(np.float32)
        self._wb_phase = self.rng.uniform(0, 2 * np.pi, 3)

    def apply(self, radiance: np.ndarray, t_s: float, rng: np.random.Generator) -> np.ndarray:
        """(H, W, 3) uint8 radiance (255 = nominal white) at time ``t_s`` -> (H, W, 3) uint8 RGB frame."""
        c = self.cfg
        sample = radiance[::8, ::8][self._sample_mask]  # AE meters what reaches the sensor (gain applied)
        mean = float((sample.mean(axis=1) * self._sample_gain).mean()) / 255.0 if sample.size else 0.5
        # auto-exposure towards a target mean (partial correction, like a slow AE loop), plus jitter
        want = (TARGET_MEAN[c.lighting] / max(mean, 1e-3)) ** 0.8
        gain = float(np.clip(want, 0.4, 4.0 if c.lighting == "night" else 2.5)) * 2.0 ** rng.normal(0, c.exposure_jitter * 0.3)
        wb = self.wb * (1 + 0.015 * np.sin(2 * np.pi * t_s / 40.0 + self._wb_phase)).astype(np.float32)
        g = wb / float(wb.mean()) * gain
        img = cv2.multiply(radiance, self._vig, scale=1.0 / 64)
        # exposure x white balance x tone curve as one per-channel 8-bit table
        x = np.arange(256, dtype=np.float32)[:, None] / 255.0
        table = np.clip(255 * np.clip(x * g[None, :], 0, 1) ** 0.92 + 0.5, 0, 255).astype(np.uint8)
        img = cv2.LUT(img, table.reshape(256, 1, 3))
        img = cv2.add(img, self._rim)
        sigma = c.blur_px * self.size[0] / 1280.0 * rng.uniform(0.8, 1.25)
        if sigma > 0.3:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        h, w = img.shape[:2]
        dy, dx = int(rng.integers(self._pad)), int(rng.integers(self._pad))
        return cv2.add(img, self._noise[dy : dy + h, dx : dx + w], dtype=cv2.CV_8U)

"""Camera effects turning rendered radiance into an 8-bit RGB frame.

In order: auto-exposure (per camera, smoothed over frames, with jitter), white balance (per sequence
and camera, slowly drifting), vignetting, the lens rim (dark barrel outside the image circle), optical
blur, sensor noise (signal-dependent, from a pre-drawn bank for speed), and 8-bit quantisation.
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
    """Stateful per-camera effects (auto-exposure memory); draw all randomness from ``rng``."""

    cfg: SynthConfig
    size: tuple[int, int]
    valid: np.ndarray
    vignette: np.ndarray
    rng: np.random.Generator
    wb: np.ndarray = field(init=False)
    exposure: float = field(init=False, default=np.nan)
    _noise: list[np.ndarray] = field(init=False)
    _rim: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = self.cfg
        self.wb = (1.0 + self.rng.normal(0, c.wb_jitter, 3)).astype(np.float32)
        if c.lighting == "night":
            self.wb *= np.array([1.06, 1.0, 0.88], np.float32)  # sodium-ish cast
        w, h = self.size
        self._noise = [self.rng.standard_normal((h, w, 3), dtype=np.float32) for _ in range(3)]
        dist = cv2.distanceTransform((~self.valid).astype(np.uint8), cv2.DIST_L2, 3)
        ring = np.exp(-dist / max(2.0, 0.01 * w))
        self._rim = (0.02 + 0.08 * ring).astype(np.float32)
        self._gain_map = (self.vignette * self.valid).astype(np.float32)

    def apply(self, radiance: np.ndarray) -> np.ndarray:
        """(H, W, 3) float32 radiance -> (H, W, 3) uint8 RGB."""
        c, rng = self.cfg, self.rng
        sample = radiance[::8, ::8][self.valid[::8, ::8]]
        mean = float(sample.mean()) if sample.size else 0.5
        want = TARGET_MEAN[c.lighting] / max(mean, 1e-3)
        want = float(np.clip(want, 0.4, 4.0 if c.lighting == "night" else 2.5))
        self.exposure = want if not np.isfinite(self.exposure) else 0.7 * self.exposure + 0.3 * want
        gain = self.exposure * 2.0 ** rng.normal(0, c.exposure_jitter * 0.3)
        self.wb = self.wb * (1 + rng.normal(0, 0.003, 3)).astype(np.float32)
        self.wb /= float(self.wb.mean())
        g = (self.wb * gain).astype(np.float32)
        img = radiance * g
        img *= self._gain_map[..., None]
        img += self._rim[..., None] * (~self.valid)[..., None]
        w = self.size[0]
        sigma = c.blur_px * w / 1280.0 * rng.uniform(0.8, 1.25)
        if sigma > 0.3:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        # sensor noise: read noise + shot noise ~ sqrt(signal); bank + random roll keeps it cheap
        n = self._noise[int(rng.integers(len(self._noise)))]
        dy, dx = int(rng.integers(n.shape[0])), int(rng.integers(n.shape[1]))
        n = np.roll(n, (dy, dx), axis=(0, 1))
        scale = c.noise_sigma / 255.0
        img += n * (scale * (0.5 + 1.2 * np.sqrt(np.clip(img, 0, 1))))
        np.clip(img, 0, 1, out=img)
        # display gamma-ish tone curve: lift shadows a little like automotive ISPs
        out = cv2.LUT((img * 255 + 0.5).astype(np.uint8), _TONE)
        return out


_TONE = np.clip(255 * (np.arange(256) / 255.0) ** 0.92, 0, 255).astype(np.uint8)

"""Surround-view BEV stitching through a lookup table built once per rig (paper §3.2.1, Fig. 3).

For every BEV pixel centre we take its ground point (ego z = 0), project it into each camera with
that camera's own model (:func:`linemark.geometry.ipm.ground_to_pixel`) and keep

* a **valid mask** per camera: the point is in the camera's FOV, lands inside the image with a
  1.5 px margin (so bilinear sampling never reads outside), and is not under the ego footprint;
* a **blend weight** per camera. Each camera has a sector score, the distance past the matching
  edge of the footprint (front: x - L/2, rear: -x - L/2, left: y - W/2, right: -y - W/2), so that
  the seams are the 45-degree lines from the footprint corners. A valid camera's raw weight is
  ``smoothstep(1 + (score - best_score) / band)``; only the two best cameras are kept and the weights
  are normalised to sum to 1. Inside a ``band_m`` wide strip along each seam the two neighbours
  cross-fade smoothly (no hard seams); outside it exactly one camera is used (no ghosting bands).

Per frame the table is applied with ``cv2.remap`` on float32 maps (faster than the fixed-point
``CV_16SC2`` maps with OpenCV 5.1 for 3-channel images on the development machine):

1. each camera's *exclusive* pixels (weight 1) are covered by row bands cut to the columns they
   need and remapped straight into the output with ``BORDER_TRANSPARENT``, so that the other pixels
   of a band's rectangle stay as they are;
2. the seam pixels of every camera pair are gathered in strips, both cameras are remapped into
   them, mixed with ``cv2.blendLinear`` and scattered back;
3. ``workers`` threads each own a range of row bands (blocks and seams of those rows).

That touches every output pixel about once, instead of undistorting whole images first
(see ``benchmarks/bench_stitch.py`` and ``docs/stitching.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from linemark.errors import CalibrationError, ConfigError, ImageError
from linemark.geometry.bev import BevSpec
from linemark.geometry.camera import in_image
from linemark.geometry.ipm import ground_to_pixel, pixel_to_ground
from linemark.geometry.rig import CAMERA_ORDER, CameraName, Rig

_OUTSIDE = -100.0
_STRIP_W = 1024
_INTERP = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}  # map value that is outside every image: remap leaves/zeros those pixels


@dataclass(frozen=True)
class StitchConfig:
    """Blending options. ``band_m``: width of the cross-fade strip along each seam (metres);
    ``image_margin_px``: distance from the image border below which a camera pixel is invalid;
    ``footprint_margin_m``: grow the masked-out ego footprint by this much; ``band_rows``: rows per
    remap block of the exclusive regions (a speed knob only); ``workers``: threads that share the
    per-frame remaps (cv2 releases the GIL; the work is split into disjoint pixel sets);
    ``interpolation``: "linear" (bilinear, default) or "nearest" (faster, aliased)."""

    band_m: float = 0.5
    image_margin_px: float = 1.5
    footprint_margin_m: float = 0.0
    band_rows: int = 64
    workers: int = 2
    interpolation: str = "linear"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.band_m) and self.band_m > 0):
            raise ConfigError(f"stitch config: field 'band_m' must be > 0, got {self.band_m}")
        if not (np.isfinite(self.image_margin_px) and self.image_margin_px >= 1.0):
            raise ConfigError(f"stitch config: field 'image_margin_px' must be >= 1, got {self.image_margin_px}")
        if self.band_rows < 1:
            raise ConfigError(f"stitch config: field 'band_rows' must be >= 1, got {self.band_rows}")
        if not 1 <= self.workers <= 16:
            raise ConfigError(f"stitch config: field 'workers' must be 1..16, got {self.workers}")
        if self.interpolation not in _INTERP:
            raise ConfigError(f"stitch config: field 'interpolation' must be one of {sorted(_INTERP)}, "
                              f"got {self.interpolation!r}")


def _sector_scores(points_in_ego: np.ndarray, length_m: float, width_m: float) -> np.ndarray:
    """(N, 3) ground points -> (4, N) sector scores in CAMERA_ORDER (metres past each footprint edge)."""
    x, y = points_in_ego[:, 0], points_in_ego[:, 1]
    return np.stack([x - length_m / 2, -x - length_m / 2, y - width_m / 2, -y - width_m / 2])


def blend_weights(valid: np.ndarray, scores: np.ndarray, band_m: float) -> np.ndarray:
    """(4, N) bool valid + (4, N) scores -> (4, N) float weights: at most two cameras > 0, sum 1
    where any camera is valid, 0 elsewhere. Pure function (see module docstring)."""
    s = np.where(valid, scores, -np.inf)
    best = s.max(axis=0)
    with np.errstate(invalid="ignore"):
        t = np.clip(1.0 + (s - best) / max(band_m, 1e-9), 0.0, 1.0)
    t = np.where(valid, t * t * (3.0 - 2.0 * t), 0.0)
    # keep the two largest weights only
    order = np.argsort(-t, axis=0)
    third = order[2:]
    np.put_along_axis(t, third, 0.0, axis=0)
    total = t.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(total > 0, t / np.where(total > 0, total, 1.0), 0.0)
    return w


@dataclass(frozen=True)
class _Block:
    """A band of rows of one camera's exclusive pixels: remapped straight into ``out[y0:y1, x0:x1]``."""

    cam: int
    y0: int
    y1: int
    x0: int
    x1: int
    map_xy: np.ndarray  # (y1 - y0, x1 - x0, 2) float32, outside where the pixel is not exclusive


@dataclass(frozen=True)
class _Seam:
    """The cross-fade pixels shared by cameras a and b, gathered into one row."""

    cam_a: int
    cam_b: int
    flat_idx3: np.ndarray  # (3 M,) indices into the flattened (H * W * 3) BEV
    map_a: np.ndarray  # (R, 1024, 2) float32, M pixels then padding
    map_b: np.ndarray  # (R, 1024, 2) float32
    w_a: np.ndarray  # (R, 1024) float32
    w_b: np.ndarray  # (R, 1024) float32


def _strip(values: np.ndarray, fill: float) -> np.ndarray:
    """(M, ...) per-pixel values -> (ceil(M / W), W, ...) float32, padded with ``fill`` (remap needs
    fewer than 32767 columns, so long seams are folded into rows of W = 1024)."""
    m = values.shape[0]
    rows = max(1, -(-m // _STRIP_W))
    out = np.full((rows * _STRIP_W,) + values.shape[1:], fill, np.float32)
    out[:m] = values
    return out.reshape((rows, _STRIP_W) + values.shape[1:])


def _row_bands(mask: np.ndarray, band_rows: int) -> list[tuple[int, int, int, int]]:
    """Cover the True pixels of (H, W) ``mask`` by row bands of <= ``band_rows`` rows, each cut to the
    columns it needs: [(y0, y1, x0, x1)]. Tight boxes keep remap from wasting time on other pixels."""
    bands = []
    rows_any = mask.any(axis=1)
    for y0 in range(0, mask.shape[0], band_rows):
        y1 = min(y0 + band_rows, mask.shape[0])
        if not rows_any[y0:y1].any():
            continue
        ys = np.nonzero(rows_any[y0:y1])[0]
        cols = np.nonzero(mask[y0:y1].any(axis=0))[0]
        bands.append((y0 + int(ys[0]), y0 + int(ys[-1]) + 1, int(cols[0]), int(cols[-1]) + 1))
    return bands


class Stitcher:
    """Four fisheye frames -> one BEV image, through a lookup table built once in ``__init__``.

    Args:
        rig: the calibrated rig (any camera models).
        spec: BEV size/scale/ego position (default 600 x 480 at 0.03 m/px).
        config: blending options.
    """

    def __init__(self, rig: Rig, spec: BevSpec | None = None, config: StitchConfig | None = None) -> None:
        self.rig = rig
        self.spec = spec or BevSpec()
        self.config = config or StitchConfig()
        h, w = self.spec.shape
        grid = self.spec.pixel_grid_ego().reshape(-1, 3)
        foot = self.spec.footprint_mask(rig.footprint, self.config.footprint_margin_m).reshape(-1)
        self._image_sizes = tuple(rig[c].image_size for c in CAMERA_ORDER)
        maps, valid = [], []
        for cam in CAMERA_ORDER:
            pix = ground_to_pixel(rig[cam], grid)
            ok = in_image(pix, rig[cam].image_size, self.config.image_margin_px) & ~foot
            maps.append(np.where(ok[:, None], pix, _OUTSIDE).astype(np.float32))
            valid.append(ok)
        valid_a = np.stack(valid)
        scores = _sector_scores(grid, rig.footprint.length_m, rig.footprint.width_m)
        weights = blend_weights(valid_a, scores, self.config.band_m).astype(np.float32)
        self._maps = np.stack(maps).reshape(4, h, w, 2)
        self._valid = valid_a.reshape(4, h, w)
        self._weights = weights.reshape(4, h, w)
        if not valid_a.any():
            raise CalibrationError(
                f"rig '{rig.name}': no camera sees any pixel of the {w}x{h} BEV at {self.spec.m_per_px:g} m/px "
                "(wrong units or poses?)")
        self._valid.setflags(write=False)
        self._weights.setflags(write=False)
        self._build_plan()

    # ---------------------------------------------------------------- the per-frame plan
    def _build_plan(self) -> None:
        h, w = self.spec.shape
        br = self.config.band_rows
        wts = self._weights.reshape(4, -1)
        n_cams = (wts > 0).sum(axis=0)
        blocks: list[_Block] = []
        for c in range(4):
            mask = (wts[c] >= 1.0 - 1e-6).reshape(h, w)
            full = np.where(mask[:, :, None], self._maps[c], _OUTSIDE).astype(np.float32)
            for y0, y1, x0, x1 in _row_bands(mask, br):
                blocks.append(_Block(c, y0, y1, x0, x1, np.ascontiguousarray(full[y0:y1, x0:x1])))
        two = np.nonzero(n_cams == 2)[0]
        # Workers own disjoint ranges of row bands: cv2.remap with BORDER_TRANSPARENT rewrites the
        # pixels it skips, so two threads must never write into the same rows at the same time.
        n_chunks = -(-h // br)
        work = np.zeros(n_chunks)
        for bl in blocks:
            work[bl.y0 // br] += bl.map_xy.shape[0] * bl.map_xy.shape[1]
        np.add.at(work, (two // w) // br, 2.0)
        n = min(self.config.workers, n_chunks)
        cuts = np.searchsorted(np.cumsum(work), np.arange(1, n) * work.sum() / n)
        owner = np.zeros(n_chunks, np.intp)
        for cut in cuts:
            owner[cut + 1:] += 1
        groups: list[tuple[list[_Block], list[_Seam]]] = [([], []) for _ in range(n)]
        for bl in blocks:
            groups[owner[bl.y0 // br]][0].append(bl)
        flat_maps = self._maps.reshape(4, -1, 2)
        if two.size:
            pair = np.sort(np.argsort(-wts[:, two], axis=0)[:2], axis=0)  # (2, M) camera ids
            key = (pair[0] * 4 + pair[1]) * n + owner[(two // w) // br]
            for k in np.unique(key):
                (a, b), g = divmod(int(k) // n, 4), int(k) % n
                idx = two[key == k]
                idx3 = (idx[:, None] * 3 + np.arange(3)).reshape(-1).astype(np.intp)
                groups[g][1].append(_Seam(a, b, idx3, _strip(flat_maps[a, idx], _OUTSIDE),
                                          _strip(flat_maps[b, idx], _OUTSIDE), _strip(wts[a, idx], 0.0),
                                          _strip(wts[b, idx], 0.0)))
        self._groups = [g for g in groups if g[0] or g[1]] or [([], [])]
        self._pool = None

    # ---------------------------------------------------------------- public tables
    @property
    def valid_masks(self) -> np.ndarray:
        """(4, H, W) bool, CAMERA_ORDER: the BEV pixels each camera can see (ego footprint excluded)."""
        return self._valid

    @property
    def weights(self) -> np.ndarray:
        """(4, H, W) float32 blend weights, CAMERA_ORDER; sum to 1 where any camera sees, else 0."""
        return self._weights

    @property
    def coverage(self) -> np.ndarray:
        """(H, W) bool: pixels that at least one camera sees."""
        return self._weights.sum(axis=0) > 0.5

    def maps_for(self, cam: CameraName | str | int, source_size: tuple[int, int] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(map_x, map_y), each float32 (H, W): the camera pixel (u, v) every BEV pixel samples, for
        ``cv2.remap(image_or_features, map_x, map_y, cv2.INTER_LINEAR)``. Invalid pixels hold -100
        (outside any image). ``source_size`` (width, height) rescales the maps for a camera image or
        feature map of another resolution (pixel-centre convention: u' = (u + 0.5) * s - 0.5)."""
        c = self._cam_index(cam)
        mx, my = self._maps[c, :, :, 0].copy(), self._maps[c, :, :, 1].copy()
        if source_size is not None:
            iw, ih = self._image_sizes[c]
            sx, sy = source_size[0] / iw, source_size[1] / ih
            valid = self._valid[c]
            mx[valid] = (mx[valid] + 0.5) * sx - 0.5
            my[valid] = (my[valid] + 0.5) * sy - 0.5
        return mx, my

    def bev_to_camera(self, bev_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) BEV pixels (u, v) -> (cam_index (N,) int in CAMERA_ORDER, pixels (N, 2)).

        The camera is the dominant one (largest weight) at the nearest BEV pixel; its pixel is the
        exact projection of the ground point. cam_index is -1 and pixels NaN where no camera sees
        the point (or it is outside the BEV).
        """
        q = np.asarray(bev_px, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != 2:
            raise ValueError(f"bev_px must have shape (N, 2), got {q.shape}")
        h, w = self.spec.shape
        ui, vi = np.rint(q[:, 0]), np.rint(q[:, 1])
        inside = np.isfinite(ui) & np.isfinite(vi) & (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
        ui_c = np.where(inside, ui, 0).astype(np.intp)
        vi_c = np.where(inside, vi, 0).astype(np.intp)
        wt = self._weights[:, vi_c, ui_c]  # (4, N)
        cam = np.where(inside & (wt.max(axis=0) > 0), wt.argmax(axis=0), -1)
        pixels = np.full((q.shape[0], 2), np.nan)
        ground = self.spec.bev_px_to_ego(q)
        for c in range(4):
            sel = cam == c
            if sel.any():
                pixels[sel] = ground_to_pixel(self.rig[CAMERA_ORDER[c]], ground[sel])
        return cam.astype(np.int64), pixels

    def camera_to_bev(self, cam: CameraName | str | int, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of camera ``cam`` -> (N, 2) BEV pixels (u, v) of their ground points;
        NaN where the ray misses the ground. May lie outside the BEV image."""
        c = self._cam_index(cam)
        ground = pixel_to_ground(self.rig[CAMERA_ORDER[c]], pixels)
        return self.spec.ego_to_bev_px(ground)

    # ---------------------------------------------------------------- per frame
    def stitch(self, images: Sequence[np.ndarray] | Mapping[CameraName | str, np.ndarray],
               out: np.ndarray | None = None) -> np.ndarray:
        """Four RGB uint8 images (sequence in CAMERA_ORDER or dict by camera name) -> (H, W, 3) uint8
        BEV. Pixels no camera sees (and the ego footprint) are black. ``out`` may be passed to reuse
        a buffer (it is overwritten)."""
        imgs = self._check_images(images)
        h, w = self.spec.shape
        if out is None:
            out = np.zeros((h, w, 3), np.uint8)
        else:
            if out.shape != (h, w, 3) or out.dtype != np.uint8 or not out.flags.c_contiguous:
                raise ValueError(f"out must be a contiguous uint8 array of shape {(h, w, 3)}")
            out[:] = 0
        if len(self._groups) == 1:
            self._run_group(self._groups[0], imgs, out)
        else:
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._pool = ThreadPoolExecutor(len(self._groups), thread_name_prefix="linemark-stitch")
            for f in [self._pool.submit(self._run_group, g, imgs, out) for g in self._groups]:
                f.result()
        return out

    def _run_group(self, group: tuple[list[_Block], list[_Seam]], imgs: list[np.ndarray], out: np.ndarray) -> None:
        interp = _INTERP[self.config.interpolation]
        for bl in group[0]:
            cv2.remap(imgs[bl.cam], bl.map_xy, None, interp, dst=out[bl.y0:bl.y1, bl.x0:bl.x1],
                      borderMode=cv2.BORDER_TRANSPARENT)
        flat = out.reshape(-1)
        for s in group[1]:
            a = cv2.remap(imgs[s.cam_a], s.map_a, None, interp, borderMode=cv2.BORDER_REPLICATE)
            b = cv2.remap(imgs[s.cam_b], s.map_b, None, interp, borderMode=cv2.BORDER_REPLICATE)
            flat[s.flat_idx3] = cv2.blendLinear(a, b, s.w_a, s.w_b).reshape(-1)[: s.flat_idx3.size]

    def stitch_reference(self, images: Sequence[np.ndarray] | Mapping[CameraName | str, np.ndarray]) -> np.ndarray:
        """Slow float reference of :meth:`stitch` (full-size float remaps, weighted sum); for tests."""
        imgs = self._check_images(images)
        acc = np.zeros(self.spec.shape + (3,), np.float32)
        for c in range(4):
            warped = cv2.remap(imgs[c], self._maps[c, :, :, 0], self._maps[c, :, :, 1], cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT)
            acc += warped.astype(np.float32) * self._weights[c][:, :, None]
        return np.clip(np.rint(acc), 0, 255).astype(np.uint8)

    # ---------------------------------------------------------------- helpers
    def _cam_index(self, cam: CameraName | str | int) -> int:
        if isinstance(cam, (int, np.integer)) and not isinstance(cam, bool):
            if not 0 <= int(cam) < 4:
                raise ValueError(f"camera index must be 0..3, got {cam}")
            return int(cam)
        return CAMERA_ORDER.index(CameraName(cam))

    def _check_images(self, images) -> list[np.ndarray]:
        if isinstance(images, Mapping):
            by_name = {}
            for k, v in images.items():
                try:
                    by_name[CameraName(k)] = v
                except ValueError:
                    raise ImageError(f"images: unknown camera '{k}' (expected front/rear/left/right)") from None
            missing = [c.value for c in CAMERA_ORDER if c not in by_name]
            if missing:
                raise ImageError(f"images: missing camera(s) {', '.join(missing)}")
            seq = [by_name[c] for c in CAMERA_ORDER]
        else:
            seq = list(images)
            if len(seq) != 4:
                raise ImageError(f"images: expected 4 images in order front, rear, left, right; got {len(seq)}")
        out = []
        for cam, img, (iw, ih) in zip(CAMERA_ORDER, seq, self._image_sizes, strict=True):
            if not isinstance(img, np.ndarray):
                raise ImageError(f"image '{cam.value}': expected a numpy array, got {type(img).__name__}")
            if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                raise ImageError(f"image '{cam.value}': expected RGB uint8 (H, W, 3), got {img.dtype} {img.shape}")
            if img.shape[:2] != (ih, iw):
                raise ImageError(f"image '{cam.value}': size is {img.shape[1]}x{img.shape[0]}, "
                                 f"the rig expects {iw}x{ih}")
            out.append(img)
        return out

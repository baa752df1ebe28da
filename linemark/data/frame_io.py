"""A sequence's frame files: RGB encode/decode, cheap integrity checks, PNG tags, video streams, and the
encoding of one frame's files (:func:`encode_frame`: its images, BEV mask PNG and ground-truth JSON).

Images are RGB uint8 (H, W, 3) in memory; cv2 works in BGR, so conversion happens here only. Everything that
decides a frame file's bytes is here or in the modules this one imports, so the synthetic generator's code
hash (:func:`~linemark.data.synth.generator_code_hash`) covers it; the folder around the frames (the
writer's ``sequence.json``, ``odometry.json``) is versioned by :data:`SEQUENCE_VERSION` instead.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from linemark.data.ground_truth import FrameGroundTruth
from linemark.errors import ImageError, SequenceError
from linemark.geometry.rig import CAMERA_ORDER, CameraName

IMAGE_EXTS = (".jpg", ".jpeg", ".png")
VIDEO_EXTS = (".mp4", ".avi", ".mkv", ".mov", ".gif", ".tif", ".tiff")
_PNG_SIG = b"\x89PNG\r\n\x1a\n"
MASK_FORMAT = "linemark.bev_mask"
SEQUENCE_VERSION = 1          # of the sequence folder's files (the frames here, the writer's JSON files)
JPEG_QUALITY = 92             # of the sequences' JPEG images


def encode_image(rgb: np.ndarray, ext: str, jpeg_quality: int = JPEG_QUALITY) -> bytes:
    """(H, W, 3) uint8 RGB (or (H, W) uint8) -> encoded bytes of ``ext`` ('.jpg' or '.png')."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if ext in (".jpg", ".jpeg") else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise ImageError(f"could not encode image as {ext}")
    return buf.tobytes()


# OpenCV >= 4.10 decodes straight to RGB: the same pixels as BGR + cvtColor, and for a 640x480 JPEG
# 1.6 instead of 2.1 ms (libjpeg-turbo writes RGB itself; cv2's BGR path costs more than the swap).
_IMREAD_RGB = getattr(cv2, "IMREAD_COLOR_RGB", None)


def decode_image(data: bytes, source: str, grey: bool = False) -> np.ndarray:
    """Encoded bytes -> (H, W, 3) uint8 RGB (or (H, W) uint8 with ``grey``); ImageError if corrupt."""
    flag = cv2.IMREAD_UNCHANGED if grey else (_IMREAD_RGB or cv2.IMREAD_COLOR)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag) if data else None
    if img is None:
        raise ImageError(f"{source}: image file is corrupt or not an image")
    if grey:
        return img if img.ndim == 2 else img[..., 0]
    return img if _IMREAD_RGB else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_image(path: Path, grey: bool = False) -> np.ndarray:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ImageError(f"{path}: cannot read image ({exc.strerror})") from None
    img = decode_image(data, str(path), grey)
    if not grey and _truncated(path, data):
        raise ImageError(f"{path}: image file is truncated")
    return img


def _truncated(path: Path, data: bytes) -> bool:
    ext = Path(path).suffix.lower()
    if ext in (".jpg", ".jpeg"):
        return not data.rstrip(b"\x00").endswith(b"\xff\xd9")
    if ext == ".png":
        return not data.endswith(b"IEND\xaeB`\x82")
    return False


def looks_intact(path: Path, size: int | None = None) -> bool:
    """Cheap integrity check without decoding: non-empty, right magic bytes at both ends."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
            if size is None:
                f.seek(0, 2)
                size = f.tell()
            if size < 16:
                return False
            f.seek(max(0, size - 16))
            tail = f.read(16)
    except OSError:
        return False
    ext = Path(path).suffix.lower()
    if ext in (".jpg", ".jpeg"):
        return head[:2] == b"\xff\xd8" and tail.rstrip(b"\x00").endswith(b"\xff\xd9")
    if ext == ".png":
        return head == _PNG_SIG and tail.endswith(b"IEND\xaeB`\x82")
    return True


def png_with_text(png: bytes, key: str, value: str) -> bytes:
    """Insert a tEXt chunk (e.g. the format and version of a mask) right after IHDR."""
    if not png.startswith(_PNG_SIG):
        raise ValueError("not a PNG stream")
    ihdr_end = 8 + 8 + struct.unpack(">I", png[8:12])[0] + 4
    body = key.encode("latin-1") + b"\x00" + value.encode("latin-1")
    chunk = struct.pack(">I", len(body)) + b"tEXt" + body + struct.pack(">I", zlib.crc32(b"tEXt" + body))
    return png[:ihdr_end] + chunk + png[ihdr_end:]


def png_text(png: bytes) -> dict[str, str]:
    """The tEXt chunks of a PNG stream."""
    out: dict[str, str] = {}
    pos = 8
    while pos + 8 <= len(png):
        n = struct.unpack(">I", png[pos : pos + 4])[0]
        kind = png[pos + 4 : pos + 8]
        if kind == b"tEXt":
            k, _, v = png[pos + 8 : pos + 8 + n].partition(b"\x00")
            out[k.decode("latin-1")] = v.decode("latin-1")
        if kind == b"IDAT":
            break
        pos += 12 + n
    return out


class VideoStream:
    """One camera's frames from a video (or multi-page image) file, read lazily through imageio.

    Frames are decoded on demand; the reader is opened once and kept.
    """

    def __init__(self, path: Path) -> None:
        import imageio.v3 as iio

        self.path = Path(path)
        try:
            self._props = iio.improps(self.path, index=None)
        except Exception as exc:  # imageio raises many plugin-specific types
            raise ImageError(f"{self.path}: cannot open video ({exc})") from None
        shape = self._props.shape
        self.num_frames = int(shape[0]) if len(shape) == 4 else 1
        self._iio = iio

    def read(self, index: int) -> np.ndarray:
        if not 0 <= index < self.num_frames:
            raise ImageError(f"{self.path}: frame {index} not in video of {self.num_frames} frames")
        try:
            img = np.asarray(self._iio.imread(self.path, index=index))
        except Exception as exc:
            raise ImageError(f"{self.path}: cannot decode frame {index} ({exc})") from None
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        return np.ascontiguousarray(img[..., :3].astype(np.uint8, copy=False))


@dataclass(frozen=True)
class EncodedFrame:
    """One frame's file contents: encoded images per camera, the mask PNG and the GT JSON."""

    images: dict[CameraName, bytes]
    image_ext: str
    mask_png: bytes | None
    gt_json: bytes | None


def encode_frame(images: dict[CameraName, np.ndarray] | list[np.ndarray], gt: FrameGroundTruth | None,
                 image_size: tuple[int, int], mask_shape: tuple[int, int], image_ext: str = ".jpg",
                 jpeg_quality: int = JPEG_QUALITY, with_gt: bool = True, where: str = "sequence") -> EncodedFrame:
    """Validate and encode a frame (images (H, W, 3) uint8 RGB at ``image_size`` (W, H))."""
    imgs = images if isinstance(images, dict) else dict(zip(CAMERA_ORDER, images, strict=True))
    w, h = image_size
    out = {}
    for cam in CAMERA_ORDER:
        img = imgs[cam]
        if img.shape != (h, w, 3) or img.dtype != np.uint8:
            raise ImageError(f"{where}: camera '{cam.value}' image is {img.shape} {img.dtype}, expected ({h}, {w}, 3) uint8")
        out[cam] = encode_image(img, image_ext, jpeg_quality)
    if not with_gt:
        return EncodedFrame(out, image_ext, None, None)
    if gt is None:
        raise SequenceError(f"{where}: frame has no ground truth but the sequence declares it")
    if gt.bev_mask.shape != tuple(mask_shape):
        raise SequenceError(f"{where}: bev_mask is {gt.bev_mask.shape}, bev_spec is {tuple(mask_shape)}")
    png = png_with_text(encode_image(gt.bev_mask, ".png"), "linemark", f"{MASK_FORMAT} version {SEQUENCE_VERSION}")
    return EncodedFrame(out, image_ext, png, json.dumps(gt.to_dict(), separators=(",", ":")).encode())

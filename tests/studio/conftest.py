"""Fixtures of the studio tests: a tiny synthetic sequence written with the library's writer (fast,
no demo needed) and the built-in demo sequence when the data module provides it."""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from linemark.data.ground_truth import FrameGroundTruth, GtLine
from linemark.data.sequence_writer import SequenceWriter
from linemark.geometry.bev import BevSpec
from linemark.geometry.ipm import pixel_to_ground
from linemark.geometry.rig import CAMERA_ORDER
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.geometry.transforms import se2_to_T
from linemark.landmarks import LandmarkType


def _lines_at(x_shift: float) -> list[GtLine]:
    """Two lane lines along the car and one parking line across, in ego metres, moving back by x_shift."""
    out = []
    for k, y in enumerate((2.2, -2.4)):
        out.append(GtLine(k + 1, LandmarkType.LANE, np.array([[-9.0, y], [9.0, y]]), dashed=False, width_m=0.15))
    x = 4.0 - x_shift
    out.append(GtLine(3, LandmarkType.PARKING, np.array([[x, 3.2], [x, 6.5]]), width_m=0.15))
    return out


def _mask(lines, spec: BevSpec) -> np.ndarray:
    m = np.zeros(spec.shape, np.uint8)
    for ln in lines:
        px = np.round(spec.ego_to_bev_px(ln.points_m)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(m, [px], False, int(ln.type), max(1, int(round(ln.width_m / spec.m_per_px))))
    return m


def _ground(rig, cam) -> np.ndarray:
    w, h = rig[cam].image_size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return pixel_to_ground(rig[cam], np.stack([u.ravel(), v.ravel()], 1))


def _render(rig, cam, g: np.ndarray, mask: np.ndarray, spec: BevSpec, seed: int) -> np.ndarray:
    w, h = rig[cam].image_size
    img = np.full((h * w, 3), 40, np.uint8)
    ok = np.all(np.isfinite(g), axis=1)
    bev = spec.ego_to_bev_px(g[ok])
    bu, bv = np.round(bev[:, 0]).astype(int), np.round(bev[:, 1]).astype(int)
    inside = (bu >= 0) & (bu < spec.width_px) & (bv >= 0) & (bv < spec.height_px)
    col = np.full((ok.sum(), 3), 90, np.uint8)
    # a checker texture so that stepping frames visibly moves the ground
    cx = (np.floor((g[ok, 0] + seed * 0.25) / 1.0) + np.floor(g[ok, 1] / 1.0)) % 2
    col[cx == 1] = 70
    cls = np.zeros(ok.sum(), np.uint8)
    cls[inside] = mask[bv[inside], bu[inside]]
    col[cls > 0] = (235, 235, 225)
    img[ok] = col
    return img.reshape(h, w, 3)


@pytest.fixture(scope="session")
def tiny_sequence(tmp_path_factory) -> Path:
    """A 12-frame sequence at 320x240 with two lane lines and a moving parking line."""
    root = tmp_path_factory.mktemp("seq") / "tiny"
    rig = synthetic_rig((320, 240))
    spec = BevSpec()
    ground = {c: _ground(rig, c) for c in CAMERA_ORDER}
    with SequenceWriter(root, rig, spec, meta={"kind": "studio-test"}, image_ext=".png", name="tiny") as wr:
        for i in range(12):
            lines = _lines_at(0.25 * i)
            mask = _mask(lines, spec)
            imgs = {c: _render(rig, c, ground[c], mask, spec, i) for c in CAMERA_ORDER}
            wr.write_frame(imgs, 0.1 * i, se2_to_T(0.25 * i, 0.0, 0.0), FrameGroundTruth(lines, mask))
    return root


@pytest.fixture(scope="session")
def demo_or_tiny(tiny_sequence) -> Path:
    """The built-in demo if the data module can make it, else the tiny sequence (never under CI:
    ``LINEMARK_CI`` set makes a demo that cannot be made an error, not a silent fallback)."""
    try:
        from linemark_studio.source import demo_sequence_path

        return demo_sequence_path()
    except Exception:
        if os.environ.get("LINEMARK_CI"):
            raise
        return tiny_sequence

"""A tiny hand-built sequence (straight aisle, two lanes, a median, parking lines with dividers,
parked cars) written with the real SequenceWriter: fast fixture for pipeline, eval and sink tests."""

from __future__ import annotations

import cv2
import numpy as np

from linemark.data.ground_truth import FrameGroundTruth, GtLine
from linemark.data.sequence_writer import SequenceWriter
from linemark.geometry.bev import BevSpec
from linemark.geometry.ipm import ground_to_pixel
from linemark.geometry.rig import CAMERA_ORDER
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.geometry.transforms import se2_to_T
from linemark.landmarks import LandmarkType
from linemark.structures import VehicleBoxes

# world lines: (id, type, (x0, y0), (x1, y1), role)
WORLD_LINES = [
    (1, LandmarkType.LANE, (-40, 1.8), (120, 1.8), ""),
    (2, LandmarkType.LANE, (-40, -1.8), (120, -1.8), ""),
    (3, LandmarkType.MEDIAN, (-40, -5.4), (120, -5.4), ""),
    (4, LandmarkType.PARKING, (-40, 6.6), (120, 6.6), "longitudinal"),
]
DIVIDERS = [(100 + k, LandmarkType.PARKING, (x, 6.6), (x, 11.0), "divider") for k, x in enumerate(np.arange(-40, 120, 2.6))]
CARS_X = np.arange(-38.7, 120, 2.6 * 2)     # parked cars in every other slot, facing edge at y = 6.9
CAR_FACE_Y = 6.9


def _to_ego(T_world_ego, p):
    q = np.linalg.inv(T_world_ego) @ np.array([p[0], p[1], 0.0, 1.0])
    return q[:2]


def frame_gt(T, spec, rig):
    lines, mask = [], np.zeros(spec.shape, np.uint8)
    width_px = max(int(round(0.15 / spec.m_per_px)), 1)
    for lid, t, a, b, role in WORLD_LINES + DIVIDERS:
        pa, pb = _to_ego(T, a), _to_ego(T, b)
        lines.append(GtLine(lid, t, np.array([pa, pb]), role=role))
        ua, ub = spec.ego_to_bev_px(np.array([pa, pb]))
        cv2.line(mask, (int(round(ua[0])), int(round(ua[1]))), (int(round(ub[0])), int(round(ub[1]))), int(t), width_px)
    boxes, cams = [], []
    near = []
    for x in CARS_X:
        p = _to_ego(T, (x, CAR_FACE_Y))
        if abs(p[0]) > 8:
            continue
        near.append(p)
        for ci, cam in enumerate(CAMERA_ORDER):
            uv = ground_to_pixel(rig[cam], np.array([[p[0], p[1]]]))[0]
            w, h = rig[cam].image_size
            if np.all(np.isfinite(uv)) and 5 < uv[0] < w - 5 and 5 < uv[1] < h:
                boxes.append([uv[0] - 8, uv[1] - 12, uv[0] + 8, uv[1]])
                cams.append(ci)
    x_min, x_max, _, _ = spec.extent_m
    if near:
        xs = np.array([p[0] for p in near])
        y = float(np.mean([p[1] for p in near]))
        lines.append(GtLine(1_000_001, LandmarkType.VEHICLE_BOUNDARY,
                            np.array([[max(xs.min() - 0.9, x_min), y], [min(xs.max() + 0.9, x_max), y]]), width_m=0.0,
                            role="boundary"))
    vb = VehicleBoxes(np.array(boxes, np.float32).reshape(-1, 4), np.ones(len(boxes)), np.array(cams, np.int8))
    return FrameGroundTruth(lines, mask, vb, np.zeros(len(boxes), np.float32))


def write_toy_sequence(root, frames=25, image_size=(160, 120), has_gt=True, missing_pose=(), time_gap_at=None):
    """Write the toy sequence to ``root``; returns the path. The ego drives along x at 2 m/s, 10 Hz,
    weaving gently (lateral 0.3 m, yaw a few degrees)."""
    rig = synthetic_rig(image_size)
    spec = BevSpec()
    rng = np.random.default_rng(0)
    w, h = image_size
    with SequenceWriter(root, rig, spec, {"toy": True}, force=True, image_ext=".png", has_ground_truth=has_gt) as wr:
        t = 0.0
        for k in range(frames):
            x = 0.2 * k
            T = se2_to_T(x, 0.3 * np.sin(x / 3), 0.1 * np.cos(x / 3))
            imgs = [np.full((h, w, 3), 90, np.uint8) + rng.integers(0, 20, (h, w, 3), dtype=np.uint8) for _ in CAMERA_ORDER]
            t += 3.0 if (time_gap_at is not None and k == time_gap_at) else 0.1
            wr.write_frame(imgs, t, None if k in missing_pose else T, frame_gt(T, spec, rig) if has_gt else None)
    return root

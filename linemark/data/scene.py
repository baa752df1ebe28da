"""A synthetic scene: world + rasters + rig + ego route, rendered frame by frame with ground truth.

All randomness comes from one seed, split into independent streams (world, ground, ceiling, route,
per-camera look), and each frame's own randomness (noise, exposure jitter) is seeded by
(seed, camera, frame index): frames are independent, so they can be rendered in any order or in
parallel and the same seed, preset and sizes always give the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from linemark.data.ground import build_ceiling, build_ground, light_field
from linemark.data.ground_truth import FrameGroundTruth
from linemark.data.labels import (
    PaintIndex,
    bev_mask,
    box_contact_pixels,
    painted_lines,
    vehicle_boundary_lines,
    vehicles_in_ego,
)
from linemark.data.layout import build_world
from linemark.data.mesh import FaceSet, Part, solid_parts, vehicle_parts
from linemark.data.photometric import CameraEffects
from linemark.data.presets import SynthConfig
from linemark.data.render import (
    EGO_ID,
    atlas_spec,
    build_atlas,
    build_lut,
    draw_faces,
    render_static,
    silhouette_box,
)
from linemark.data.trajectory import plan_trajectory
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER, CameraName
from linemark.geometry.synthetic_rig import synthetic_rig
from linemark.landmarks import BOUNDARY_MAX_LATERAL_M
from linemark.structures import VehicleBoxes

DRAW_RANGE_M = 24.0      # solids farther than this are not drawn (30 m at >= 640 px wide)
GT_RANGE_M = 20.0


@dataclass(frozen=True)
class RenderedFrame:
    """One frame: images (CAMERA_ORDER dict, (H, W, 3) uint8 RGB), pose, time, GT, id buffers."""

    index: int
    timestamp_s: float
    T_world_ego: np.ndarray
    images: dict[CameraName, np.ndarray]
    gt: FrameGroundTruth
    ids: dict[CameraName, np.ndarray]
    faces: FaceSet | None = None


class SyntheticScene:
    """Build once (world ~3 s), then :meth:`render` any frame index in [0, frames)."""

    def __init__(self, cfg: SynthConfig, seed: int, frames: int, image_size: tuple[int, int] = (1280, 960),
                 bev_spec: BevSpec | None = None) -> None:
        self.cfg = cfg
        self.seed = int(seed)
        self.bev_spec = bev_spec or BevSpec()
        streams = np.random.SeedSequence(self.seed).spawn(8)
        rng = [np.random.default_rng(s) for s in streams]
        self.world = build_world(cfg, rng[0])
        # small images never resolve 2 cm of floor: a 4 cm raster builds 4x faster and looks the same
        self.ground = build_ground(self.world, rng[1], cfg.lighting, m_per_px=0.02 if image_size[0] >= 640 else 0.04)
        self.ceiling = build_ceiling(self.world, rng[2], cfg.lighting)
        self.trajectory = plan_trajectory(self.world, cfg, frames, rng[3])
        self.rig = synthetic_rig(tuple(image_size))
        self.atlas_spec = atlas_spec(int(image_size[0]), self.ground, self.ceiling)
        ego_colour = self.world.palette.get("ego_colour", (0.8, 0.8, 0.8))
        gloss = float(self.world.palette.get("gloss", 0.15))
        self.luts = {c: build_lut(self.rig[c], self.atlas_spec, self.world.ceiling_h_m, ego_colour, cfg.lighting, gloss)
                     for c in CAMERA_ORDER}
        fx_seeds = streams[4].spawn(len(CAMERA_ORDER))
        self.effects = {c: CameraEffects(cfg, self.rig[c].image_size, self.luts[c].valid,
                                         self.luts[c].vignette * self.luts[c].floor_gain,
                                         np.random.default_rng(s)) for c, s in zip(CAMERA_ORDER, fx_seeds, strict=True)}
        m = 0.25
        sx, sy = self.world.size_m
        self._light = light_field(self.world, (int(sy / m) + 1, int(sx / m) + 1), (0.0, 0.0), m, cfg.lighting)
        self._light_m = m
        self._subdiv = self.luts[CAMERA_ORDER[0]].subdiv
        # scenery and parked cars never move: one face set, its colours computed once
        parts: list[Part] = []
        self._detail = int(image_size[0]) >= 640
        self._range_m = 30.0 if self._detail else DRAW_RANGE_M
        for sol in self.world.solids:
            if sol.kind == "wheelstop" and not self._detail:
                continue  # a 12 cm bar is about a pixel tall below 640 px: not worth its faces
            parts += solid_parts(sol, self.world.ceiling_h_m, self._detail, (sx / 2, sy / 2))
        for v in self.world.vehicles:
            if v.parked:
                parts += vehicle_parts(v, v.center_w[0], v.center_w[1], v.yaw_rad, self._detail)
        self._static = FaceSet.from_parts(parts, self._subdiv)
        self._static_colours = self._colours(self._static)
        self._static_always = self._static.part_bias > 100  # walls
        self.paint = PaintIndex(self.world.strokes)
        self._valid_u16 = {c: self.luts[c].valid.astype(np.uint16) for c in CAMERA_ORDER}

    def __len__(self) -> int:
        return len(self.trajectory.timestamps_s)

    def _light_at(self, xyz: np.ndarray) -> np.ndarray:
        m = self._light_m
        u = np.clip((xyz[:, 0] / m).astype(int), 0, self._light.shape[1] - 1)
        v = np.clip((xyz[:, 1] / m).astype(int), 0, self._light.shape[0] - 1)
        return self._light[v, u]

    def _colours(self, fs: FaceSet) -> np.ndarray:
        """(F, 3) uint8-scale colours: albedo x (ambient + top light + a little side light) x floor light."""
        shade = 0.55 + 0.45 * np.clip(fs.normals[:, 2], 0, 1) + 0.12 * fs.normals[:, 0] + 0.05 * fs.normals[:, 1]
        light = self._light_at(fs.centres)
        # glossy car paint and glass mirror the bright ceiling: a grey "environment" term, strongest
        # on upward faces, keeps black cars from rendering as flat black boxes
        env = np.where(fs.object_id > 0, 0.05 + 0.12 * np.clip(fs.normals[:, 2], 0, 1), 0.0) * light
        return np.clip((fs.albedo * (shade * light)[:, None] + env[:, None]) * 255.0 + 0.5, 0, 255).astype(np.uint8)

    def render(self, i: int) -> RenderedFrame:
        """Frame ``i``: four camera images, ground truth, and the object-id buffers (for tests)."""
        t = float(self.trajectory.timestamps_s[i])
        T = self.trajectory.T_world_ego(i)
        ego_xy = T[:2, 3]
        ego_fw = T[:2, 0]
        present, moving_parts = [], []
        for v, pose in self.world.vehicles_at(t):
            d = np.asarray(pose[:2]) - ego_xy
            if np.hypot(*d) > self._range_m:
                continue
            # moving cars never drive through the ego: drop them while they would overlap it
            if not v.parked:
                if abs(d @ ego_fw) < 5.0 and abs(d[0] * ego_fw[1] - d[1] * ego_fw[0]) < 2.2:
                    continue
                moving_parts += vehicle_parts(v, *pose, detail=self._detail)
            present.append((v, pose))
        near = self._static_always | (np.linalg.norm(self._static.part_centroids[:, :2] - ego_xy, axis=1) < self._range_m)
        fs = self._static.select_parts(near)
        colours = self._static_colours[near[self._static.part]]
        if moving_parts:
            mv = FaceSet.from_parts(moving_parts, self._subdiv)
            fs = FaceSet.concat(fs, mv)
            colours = np.concatenate([colours, self._colours(mv)])
        colours = np.ascontiguousarray(colours)
        atlas = build_atlas(self.atlas_spec, self.ground, self.ceiling, T)
        frame_rngs = [np.random.default_rng([self.seed, 1000 + ci, i]) for ci in range(len(CAMERA_ORDER))]
        ego_light = float(self._light_at(T[:3, 3][None])[0])
        images, ids_out = {}, {}
        boxes, cams, tids, parked, occ, visible = [], [], [], [], [], []
        for ci, cam in enumerate(CAMERA_ORDER):
            lut = self.luts[cam]
            w, h = lut.size
            rad = render_static(lut, atlas)
            ids = np.zeros((h, w), np.uint16)
            drawn, uv = draw_faces(lut, fs, T, rad, ids, colours)
            lut.paint_ego(rad, ids, ego_light, EGO_ID)
            flat_i = ids.reshape(-1)
            ids *= self._valid_u16[cam]  # outside the image circle nothing is seen
            counts = np.bincount(flat_i, minlength=EGO_ID + 1)
            min_px = max(6, int(2e-4 * w * h))
            face_obj = fs.object_id[drawn]
            face_part = fs.part[drawn]
            for v, _ in present:
                vis = int(counts[v.track_id])
                if vis < min_px:
                    continue
                mine = face_obj == v.track_id
                sil = silhouette_box(lut, uv[mine], face_part[mine])
                if sil is None:
                    continue
                box, full = sil
                boxes.append(box)
                cams.append(ci)
                tids.append(v.track_id)
                parked.append(v.parked)
                occ.append(float(np.clip(1.0 - vis / max(full, vis, 1), 0.0, 1.0)))
                # visible pixels lie inside the amodal box: search only there
                c0, r0 = int(box[0] + 0.5), int(box[1] + 0.5)
                rows, cols = np.nonzero(ids[r0 : int(box[3] + 0.5), c0 : int(box[2] + 0.5)] == v.track_id)
                visible.append((c0 + cols.min() - 0.5, r0 + rows.min() - 0.5, c0 + cols.max() + 0.5, r0 + rows.max() + 0.5)
                               if len(rows) else (np.nan,) * 4)
            images[cam] = self.effects[cam].apply(rad, t, frame_rngs[ci])
            ids_out[cam] = ids
        v3 = vehicles_in_ego(present, T, GT_RANGE_M)
        x_min, x_max, y_min, y_max = self.bev_spec.extent_m
        lines = painted_lines(self.paint, T, self.bev_spec)
        lines += vehicle_boundary_lines(v3, (x_min, x_max), min(BOUNDARY_MAX_LATERAL_M, max(-y_min, y_max)),
                                        footprint=self.rig.footprint)
        vb = VehicleBoxes(np.array(boxes, np.float32).reshape(-1, 4), np.ones(len(boxes), np.float32),
                          np.array(cams, np.int8), np.array(tids, np.int32), np.array(parked, bool))
        vb = VehicleBoxes(vb.boxes_xyxy, vb.scores, vb.camera, vb.track_id, vb.parked, box_contact_pixels(self.rig, vb, v3))
        gt = FrameGroundTruth(lines, bev_mask(self.paint, T, self.bev_spec), vb, np.array(occ, np.float32), v3,
                              np.array(visible, np.float32).reshape(-1, 4))
        return RenderedFrame(i, t, T, images, gt, ids_out, fs)


def preview_grid(images: dict[CameraName, np.ndarray], width: int = 1280) -> np.ndarray:
    """2x2 mosaic (front, rear / left, right) of a frame's images, (H, W, 3) uint8 RGB."""
    tiles = [images[c] for c in CAMERA_ORDER]
    h, w = tiles[0].shape[:2]
    s = width / (2 * w)
    tiles = [cv2.resize(t, (int(w * s), int(h * s)), interpolation=cv2.INTER_AREA) for t in tiles]
    return np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])

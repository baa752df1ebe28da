"""Fisheye renderer of the synthetic world through the rig's own camera models.

Because the rig is rigid on the ego and the floor and ceiling are horizontal planes, every pixel's
ray meets them at a *fixed* ego-frame point. :class:`CameraLut` precomputes, once per camera, those
points (floor, ceiling, and the ceiling point seen mirrored in the glossy floor), a mip level per
floor pixel (from its ground footprint) and the ego body's own pixels. Per frame the points are moved
into the world by ``T_world_ego`` and sampled from the world rasters with ``cv2.remap``.
Solids (cars, pillars, walls) are convex parts of planar quads whose subdivided edges are projected
through the camera model (so the fisheye bends them) and filled far to near (painter's algorithm),
writing colours and an object-id buffer. Photometric effects are applied by ``photometric.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from linemark.data.ground import Raster
from linemark.data.mesh import Part, face_normals, subdivide_boundary
from linemark.geometry.camera import FisheyeCamera
from linemark.geometry.rig import CAMERA_ORDER, Rig, RigCamera
from linemark.geometry.transforms import inv_T

EGO_ID = 65535
SCENERY_ID = 65534
GLOSS = 0.22
# ego body as two boxes (ego frame, metres): lower body and cabin; cameras sit just outside them
EGO_BOXES = (((-2.25, -0.90, 0.20), (2.25, 0.90, 0.95)), ((-1.25, -0.76, 0.95), (1.0, 0.76, 1.45)))


def project_clamped(model, points_in_cam: np.ndarray) -> np.ndarray:
    """Like ``model.project`` but points beyond a fisheye's FOV land on the image-circle rim instead of
    NaN, so that faces crossing the FOV boundary still fill up to the rim. (N, 3) -> (N, 2)."""
    if not isinstance(model, FisheyeCamera):
        return model.project(points_in_cam)
    x, y, z = points_in_cam[:, 0], points_in_cam[:, 1], points_in_cam[:, 2]
    r = np.hypot(x, y)
    theta = np.minimum(np.arctan2(r, z), model.max_theta_rad + np.deg2rad(2.0))
    k1, k2, k3, k4 = model.k
    t2 = theta * theta
    td = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    rs = np.where(r > 1e-12, r, 1.0)
    xd, yd = x / rs * td, y / rs * td
    return np.stack([model.fx * (xd + model.skew * yd) + model.cx, model.fy * yd + model.cy], axis=1)


def _ray_boxes(o: np.ndarray, d: np.ndarray, boxes) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit distance (N,) (inf = miss) and the hit face normal (N, 3) of rays o + t d."""
    best = np.full(len(d), np.inf)
    normal = np.zeros((len(d), 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi in boxes:
            t1 = (np.asarray(lo) - o) / d
            t2 = (np.asarray(hi) - o) / d
            tmin_ax = np.minimum(t1, t2)
            tmin = np.nanmax(tmin_ax, axis=1)
            tmax = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (tmax >= np.maximum(tmin, 0)) & (tmin > 0) & (tmin < best)
            ax = np.nanargmax(np.where(np.isfinite(tmin_ax), tmin_ax, -np.inf), axis=1)
            best[hit] = tmin[hit]
            n = np.zeros((len(d), 3))
            n[np.arange(len(d)), ax] = -np.sign(d[np.arange(len(d)), ax])
            normal[hit] = n[hit]
    return best, normal


@dataclass
class CameraLut:
    """Per-camera precomputation (see the module docstring). Flat pixel indices are row-major."""

    cam: RigCamera
    valid: np.ndarray            # (H, W) bool inside the lens FOV
    ego_idx: np.ndarray          # flat indices of ego-body pixels
    ego_rgb: np.ndarray          # (n, 3) float32 shading x colour of those pixels (0..1)
    floor_levels: list[tuple[np.ndarray, np.ndarray]]  # per mip level: (flat idx, (n, 2) ego xy)
    floor_idx: np.ndarray        # all floor pixels
    floor_xy: np.ndarray         # (n, 2) ego xy of all floor pixels (order of floor_idx)
    floor_gain: np.ndarray       # (n,) float32 ego shadow / headlights on the floor
    mirror_xy: np.ndarray        # (n, 2) ego xy on the ceiling seen in the glossy floor
    mirror_w: np.ndarray         # (n,) float32 reflection weight (Fresnel-like, grazing = strong)
    ceil_idx: np.ndarray
    ceil_xy: np.ndarray
    vignette: np.ndarray         # (H, W) float32
    subdiv: int

    @property
    def size(self) -> tuple[int, int]:
        return self.cam.image_size


def build_lut(cam: RigCamera, ceiling_h: float, ego_colour, lighting: str, max_level: int = 5,
              ground_m_per_px: float = 0.02) -> CameraLut:
    w, h = cam.image_size
    v, u = np.mgrid[0:h, 0:w]
    px = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    o, d = cam.rays_in_ego(px)
    valid = np.all(np.isfinite(d), axis=1)
    d = np.where(valid[:, None], d, np.array([0.0, 0.0, 1.0]))
    t_body, n_body = _ray_boxes(o, d, EGO_BOXES)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 2] < -1e-6, -o[2] / d[:, 2], np.inf)
        t_ceil = np.where(d[:, 2] > 1e-6, (ceiling_h - o[2]) / d[:, 2], np.inf)
    body = valid & (t_body < np.minimum(t_floor, t_ceil))
    floor = valid & ~body & np.isfinite(t_floor) & (t_floor < 150.0)
    ceil = valid & ~body & np.isfinite(t_ceil) & (t_ceil < 150.0)
    p_floor = o + d * np.where(np.isfinite(t_floor), t_floor, 0.0)[:, None]
    # mip level from the floor footprint of one pixel (finite differences on the image grid)
    grid = p_floor[:, :2].reshape(h, w, 2)
    du = np.linalg.norm(np.diff(grid, axis=1, append=grid[:, -1:]), axis=2)
    dv = np.linalg.norm(np.diff(grid, axis=0, append=grid[-1:]), axis=2)
    foot = np.maximum(du, dv).ravel()
    level = np.clip(np.floor(np.log2(np.maximum(foot, 1e-9) / ground_m_per_px) + 0.5), 0, max_level).astype(int)
    fidx = np.flatnonzero(floor)
    levels = [(fidx[level[fidx] == k].astype(np.int64), p_floor[fidx[level[fidx] == k], :2].astype(np.float32))
              for k in range(max_level + 1)]
    # mirror of the ceiling: continue the reflected ray (dz -> -dz) up to the ceiling
    df = d[fidx]
    t_m = ceiling_h / np.maximum(-df[:, 2], 1e-6)
    mirror = p_floor[fidx, :2] + df[:, :2] * t_m[:, None]
    cos_i = np.clip(-df[:, 2], 0, 1)
    mirror_w = (GLOSS * (0.25 + 0.75 * (1 - cos_i) ** 3)).astype(np.float32)
    # ego contact shadow (ambient occlusion) and, at night, headlight / reversing-light pools
    fx, fy = p_floor[fidx, 0], p_floor[fidx, 1]
    dx = np.maximum(np.abs(fx) - 2.35, 0)
    dy = np.maximum(np.abs(fy) - 0.95, 0)
    dist = np.hypot(dx, dy)
    gain = 1.0 - 0.45 * np.exp(-dist / 0.35)
    if lighting == "night":
        head = np.exp(-(((fx - 6.0) / 4.5) ** 2) - (fy / (1.2 + 0.35 * np.maximum(fx - 2.3, 0))) ** 2) * (fx > 2.2)
        rev = 0.4 * np.exp(-(((fx + 3.5) / 1.8) ** 2) - (fy / 1.4) ** 2) * (fx < -2.2)
        gain = gain * (1.0 + 3.5 * head + rev)
    cidx = np.flatnonzero(ceil)
    p_ceil = o + d * np.where(np.isfinite(t_ceil), t_ceil, 0.0)[:, None]
    # ego body shading: colour x (ambient + top light), darker towards grazing views
    bidx = np.flatnonzero(body)
    nb = n_body[bidx]
    shade = 0.45 + 0.45 * np.clip(nb[:, 2], 0, 1) + 0.15 * np.abs(nb[:, 1]) + 0.1 * (-d[bidx, 2])
    col = np.asarray(ego_colour, np.float32)
    ego_rgb = np.clip(col[None] * shade[:, None] + 0.08, 0, 1.2).astype(np.float32)
    # vignette: natural cos^4-like falloff towards the rim
    rays_cam = cam.model.unproject(px)
    theta = np.arccos(np.clip(rays_cam[:, 2], -1, 1))
    tmax = getattr(cam.model, "max_theta_rad", np.deg2rad(95))
    vig = (1.0 - 0.45 * np.clip(np.nan_to_num(theta / tmax, nan=1.0), 0, 1) ** 2.2).reshape(h, w).astype(np.float32)
    return CameraLut(cam, valid.reshape(h, w), bidx.astype(np.int64), ego_rgb, levels, fidx.astype(np.int64),
                     p_floor[fidx, :2].astype(np.float32), gain.astype(np.float32), mirror.astype(np.float32),
                     mirror_w, cidx.astype(np.int64), p_ceil[cidx, :2].astype(np.float32), vig,
                     subdiv=max(4, int(round(w / 110))))


def _sample(raster: Raster, level: int, xy_ego: np.ndarray, R2: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """Sample ``raster`` level at ego points moved into the world: (n, 2) -> (n, 3) uint8."""
    if len(xy_ego) == 0:
        return np.zeros((0, 3), np.uint8)
    lvl = min(level, len(raster.levels) - 1)
    s = raster.m_per_px * (2 ** lvl)
    A = (R2 / s).astype(np.float32)
    b = ((t2 - np.asarray(raster.origin_m)) / s + (0.5 / 2 ** lvl - 0.5)).astype(np.float32)
    uv = xy_ego @ A.T + b
    mx = np.ascontiguousarray(uv[:, 0]).reshape(1, -1)
    my = np.ascontiguousarray(uv[:, 1]).reshape(1, -1)
    out = cv2.remap(raster.levels[lvl], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1, 3)


@dataclass(frozen=True)
class CameraRender:
    """One rendered view before photometric effects: ``radiance`` (H, W, 3) float32 (0..1 nominal),
    ``ids`` (H, W) uint16 object ids (vehicle track id, SCENERY_ID, EGO_ID, 0 = floor/ceiling)."""

    radiance: np.ndarray
    ids: np.ndarray


def render_static(lut: CameraLut, ground: Raster, ceiling: Raster, T_world_ego: np.ndarray) -> np.ndarray:
    """Floor + ceiling + mirror + ego body: (H, W, 3) float32 radiance."""
    w, h = lut.size
    R2 = T_world_ego[:2, :2]
    t2 = T_world_ego[:2, 3]
    out = np.zeros((h * w, 3), np.float32)
    for k, (idx, xy) in enumerate(lut.floor_levels):
        if len(idx):
            out[idx] = _sample(ground, k, xy, R2, t2)
    if len(lut.floor_idx):
        fl = out[lut.floor_idx]
        mir = _sample(ceiling, 2, lut.mirror_xy, R2, t2).astype(np.float32)
        out[lut.floor_idx] = fl * lut.floor_gain[:, None] + mir * lut.mirror_w[:, None]
    if len(lut.ceil_idx):
        out[lut.ceil_idx] = _sample(ceiling, 0, lut.ceil_xy, R2, t2)
    out *= 1.0 / 255.0
    return out.reshape(h, w, 3)


def draw_parts(lut: CameraLut, parts: list[Part], T_world_ego: np.ndarray, image: np.ndarray, ids: np.ndarray,
               light_at) -> None:
    """Fill the front faces of ``parts`` far to near into ``image`` (float32) and ``ids`` (uint16)."""
    if not parts:
        return
    cam = lut.cam
    T_cam_world = inv_T(T_world_ego @ cam.T_ego_cam)
    cam_w = (T_world_ego @ cam.T_ego_cam)[:3, 3]
    order = sorted(range(len(parts)), key=lambda i: -(np.linalg.norm(parts[i].centroid - cam_w) + parts[i].bias))
    n = lut.subdiv
    for i in order:
        p = parts[i]
        normals = face_normals(p.faces)
        centres = p.faces.mean(axis=1)
        front = np.einsum("ij,ij->i", normals, cam_w - centres) > 1e-9
        if not front.any():
            continue
        faces = p.faces[front]
        pts = subdivide_boundary(faces, n).reshape(-1, 3)
        pc = pts @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        if isinstance(cam.model, FisheyeCamera):
            theta = np.arctan2(np.hypot(pc[:, 0], pc[:, 1]), pc[:, 2]).reshape(len(faces), -1)
            inside = (theta <= cam.model.max_theta_rad + 0.02).any(axis=1)
        else:
            inside = np.ones(len(faces), bool)
        uv = project_clamped(cam.model, pc).reshape(len(faces), -1, 2)
        light = light_at(centres[front])
        shade = 0.55 + 0.5 * np.clip(normals[front][:, 2], 0, 1) + 0.12 * normals[front][:, 0]
        cols = p.albedo[front] * (shade * light)[:, None]
        for f in np.flatnonzero(inside & np.all(np.isfinite(uv), axis=(1, 2))):
            poly = [np.round(uv[f] * 16).astype(np.int32)]
            cv2.fillPoly(image, poly, tuple(float(c) for c in cols[f]), lineType=cv2.LINE_8, shift=4)
            cv2.fillPoly(ids, poly, int(p.object_id) if p.object_id else SCENERY_ID, lineType=cv2.LINE_8, shift=4)


def amodal_silhouette(lut: CameraLut, parts: list[Part], T_world_ego: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The full (unoccluded) silhouette of one object's parts: (box_xyxy (4,) in pixels, its pixel
    count) or None when it misses the image. The box is the extent of the *projected geometry*
    (subdivided edges), clipped to the image; the count comes from rasterising it alone."""
    cam = lut.cam
    T_cam_world = inv_T(T_world_ego @ cam.T_ego_cam)
    cam_w = (T_world_ego @ cam.T_ego_cam)[:3, 3]
    w, h = lut.size
    polys = []
    allpts = []
    for p in parts:
        normals = face_normals(p.faces)
        front = np.einsum("ij,ij->i", normals, cam_w - p.faces.mean(axis=1)) > 1e-9
        if not front.any():
            continue
        pc = subdivide_boundary(p.faces[front], lut.subdiv).reshape(-1, 3) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        if isinstance(cam.model, FisheyeCamera):
            theta = np.arctan2(np.hypot(pc[:, 0], pc[:, 1]), pc[:, 2]).reshape(front.sum(), -1)
            keep = (theta <= cam.model.max_theta_rad + 0.02).any(axis=1)
        else:
            keep = np.ones(front.sum(), bool)
        uv = project_clamped(cam.model, pc).reshape(front.sum(), -1, 2)[keep]
        uv = uv[np.all(np.isfinite(uv), axis=(1, 2))]
        polys.extend(uv)
        if len(uv):
            allpts.append(uv.reshape(-1, 2))
    if not allpts:
        return None
    pts = np.concatenate(allpts)
    x0, y0 = np.clip(pts.min(axis=0), -0.5, [w - 0.5, h - 0.5])
    x1, y1 = np.clip(pts.max(axis=0), -0.5, [w - 0.5, h - 0.5])
    if x1 - x0 < 1 or y1 - y0 < 1:
        return None
    c0, r0 = int(np.floor(x0)), int(np.floor(y0))
    c1, r1 = int(np.ceil(x1)) + 1, int(np.ceil(y1)) + 1
    mask = np.zeros((r1 - r0 + 1, c1 - c0 + 1), np.uint8)
    off = np.array([c0, r0])
    for q in polys:  # one call per face: a multi-polygon fillPoly uses the even-odd rule
        cv2.fillPoly(mask, [np.round((q - off) * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    # silhouette pixels outside the lens FOV do not count (they are never rendered)
    vr0, vc0 = max(r0, 0), max(c0, 0)
    sub_valid = lut.valid[vr0 : min(r1 + 1, h), vc0 : min(c1 + 1, w)]
    sub = mask[vr0 - r0 : vr0 - r0 + sub_valid.shape[0], vc0 - c0 : vc0 - c0 + sub_valid.shape[1]]
    count = int(np.count_nonzero(sub & sub_valid))
    return np.array([x0, y0, x1, y1], np.float32), np.array(count)


def build_luts(rig: Rig, ceiling_h: float, ego_colour, lighting: str) -> dict:
    return {c: build_lut(rig[c], ceiling_h, ego_colour, lighting) for c in CAMERA_ORDER}

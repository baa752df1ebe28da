"""Fisheye renderer of the synthetic world through the rig's own camera models.

Because the rig is rigid on the ego and the floor and ceiling are horizontal planes, every pixel's
ray meets them at a *fixed* ego-frame point. So, once per camera, :func:`build_lut` computes those
points (floor, ceiling, and the ceiling point seen mirrored in the glossy floor), a level of detail
per pixel (from its floor footprint and distance) and the ego body's own pixels, and turns them into
fixed remap tables into an *atlas*: a stack of ego-aligned windows of the world rasters, one per
level (2, 4, 8 ... cm/px), which :func:`build_atlas` warps once per frame from ``T_world_ego``. A
frame's floor and ceiling are then two fixed-point ``cv2.remap`` calls per camera.

Solids (cars, pillars, walls) are convex parts of planar quads whose subdivided edges are projected
through the camera model (so the fisheye bends them) and filled far to near (painter's algorithm)
into the image and an object-id buffer (see :func:`draw_faces`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from linemark.data.ground import Raster
from linemark.data.mesh import FaceSet
from linemark.geometry.camera import FisheyeCamera
from linemark.geometry.rig import RigCamera

EGO_ID = 65535
SCENERY_ID = 65534
GLOSS = 0.16
GROUND_LEVELS = 6
CEIL_LEVELS = 3
# ego body as two boxes (ego frame, metres): lower body and cabin; the cameras sit just outside them
EGO_BOXES = (((-2.2, -0.84, 0.22), (2.08, 0.84, 1.04)), ((-1.25, -0.72, 1.04), (1.0, 0.72, 1.45)))


# -------------------------------------------------------------------------------- camera helpers
def unproject_fast(model, pixels: np.ndarray, iters: int = 8) -> np.ndarray:
    """``model.unproject`` for many pixels; for the fisheye model a Newton solve started at
    theta = theta_d, which converges to machine precision in a few iterations. (N, 2) -> (N, 3)."""
    if not isinstance(model, FisheyeCamera):
        return model.unproject(pixels)
    yd = (pixels[:, 1] - model.cy) / model.fy
    xd = (pixels[:, 0] - model.cx) / model.fx - model.skew * yd
    theta_d = np.hypot(xd, yd)
    k1, k2, k3, k4 = model.k
    theta = np.minimum(theta_d, model.max_theta_rad)
    for _ in range(iters):
        t2 = theta * theta
        f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
        df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
        theta = np.clip(theta - f / df, 0.0, model.max_theta_rad)
    t2m = model.max_theta_rad ** 2
    td_max = model.max_theta_rad * (1 + t2m * (k1 + t2m * (k2 + t2m * (k3 + t2m * k4))))
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(theta_d > 1e-15, np.sin(theta) / np.where(theta_d > 1e-15, theta_d, 1.0), 1.0)
    rays = np.stack([xd * s, yd * s, np.cos(theta)], axis=1)
    rays[theta_d > td_max + 1e-12] = np.nan
    return rays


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
    rows = np.arange(len(d))
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi in boxes:
            t1 = (np.asarray(lo) - o) / d
            t2 = (np.asarray(hi) - o) / d
            tmin_ax = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf)
            tmin = tmin_ax.max(axis=1)
            tmax = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=1)
            hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
            ax = tmin_ax.argmax(axis=1)
            n = np.zeros((len(d), 3))
            n[rows, ax] = -np.sign(d[rows, ax])
            best[hit] = tmin[hit]
            normal[hit] = n[hit]
    return best, normal


# -------------------------------------------------------------------------------- atlas
@dataclass(frozen=True)
class AtlasSpec:
    """Window size ``n_px`` and per-level metres per pixel; ground levels first, then ceiling levels."""

    n_px: int
    ground_m: tuple[float, ...]
    ceil_m: tuple[float, ...]

    @property
    def levels(self) -> tuple[float, ...]:
        return self.ground_m + self.ceil_m

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.levels) * self.n_px + 2, self.n_px)  # 2 black rows at the end

    @property
    def black_row(self) -> int:
        return len(self.levels) * self.n_px

    def half_m(self, k: int) -> float:
        return 0.5 * self.n_px * self.levels[k] * 0.97

    def to_atlas(self, xy_ego: np.ndarray, k: int) -> np.ndarray:
        """(n, 2) ego xy -> (n, 2) atlas (col, row) on level k."""
        c0 = self.n_px / 2 - 0.5
        return np.stack([c0 + xy_ego[:, 0] / self.levels[k], c0 + xy_ego[:, 1] / self.levels[k] + k * self.n_px], 1)


def atlas_spec(image_width: int, ground: Raster, ceiling: Raster) -> AtlasSpec:
    n = int(2 ** np.clip(np.round(np.log2(image_width * 0.4)), 7, 10))
    return AtlasSpec(n, tuple(ground.m_per_px * 2 ** k for k in range(GROUND_LEVELS)),
                     tuple(ceiling.m_per_px * 2 ** k for k in range(CEIL_LEVELS)))


def build_atlas(spec: AtlasSpec, ground: Raster, ceiling: Raster, T_world_ego: np.ndarray) -> np.ndarray:
    """Warp the world rasters into the ego-aligned windows of ``spec``: (rows, n_px, 3) uint8."""
    atlas = np.zeros((*spec.shape, 3), np.uint8)
    R2, t2 = T_world_ego[:2, :2], T_world_ego[:2, 3]
    n = spec.n_px
    c0 = n / 2 - 0.5
    for k, m_win in enumerate(spec.levels):
        raster, lvl = (ground, k) if k < GROUND_LEVELS else (ceiling, k - GROUND_LEVELS)
        lvl = min(lvl, len(raster.levels) - 1)
        src = raster.levels[lvl]
        s = raster.m_per_px * 2 ** lvl
        # window px (c, r) -> ego (x, y) = ((c, r) - c0) m_win -> world R2 (x, y) + t2 -> raster level px
        # (pyrDown keeps level-k pixel j at level-0 position j 2^k)
        A = R2 * (m_win / s)
        b = (R2 @ np.array([-c0 * m_win, -c0 * m_win]) + t2 - np.asarray(raster.origin_m)) / s
        M = np.hstack([A, b[:, None]])
        cv2.warpAffine(src, M, (n, n), dst=atlas[k * n : (k + 1) * n], flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                       borderMode=cv2.BORDER_REPLICATE)
    return atlas


# -------------------------------------------------------------------------------- per-camera LUT
@dataclass
class CameraLut:
    """Per-camera precomputation (see the module docstring)."""

    cam: RigCamera
    valid: np.ndarray          # (H, W) bool inside the lens FOV
    maps: tuple                # fixed-point remap tables (floor + ceiling)
    mirror_maps: tuple         # remap tables of the mirrored ceiling (black elsewhere)
    floor_gain: np.ndarray     # (H, W) float32 light gain (ego contact shadow, headlights), 1 off the floor
    mirror_gain: np.ndarray    # (H, W, 3) uint8, reflection weight x 255
    ego_idx: np.ndarray        # flat indices of ego-body pixels
    ego_rgb: np.ndarray        # (n, 3) float32 shaded ego body colour 0..1
    vignette: np.ndarray       # (H, W) float32
    floor_mask: np.ndarray     # (H, W) bool pixels that see the floor
    subdiv: int
    ego_box: tuple[int, int, int, int] = (0, 0, 0, 0)  # rows r0:r1, cols c0:c1 holding the ego body
    ego_crop: np.ndarray | None = None                 # (r1-r0, c1-c0, 3) uint8 body colour at half light
    ego_crop_mask: np.ndarray | None = None            # (r1-r0, c1-c0) bool

    def __post_init__(self) -> None:
        w, h = self.cam.image_size
        if len(self.ego_idx) and self.ego_crop is None:
            rows, cols = np.divmod(self.ego_idx, w)
            r0, r1, c0, c1 = int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1
            crop = np.zeros((r1 - r0, c1 - c0, 3), np.uint8)
            mask = np.zeros((r1 - r0, c1 - c0), bool)
            crop[rows - r0, cols - c0] = np.clip(self.ego_rgb * 127.5, 0, 255).astype(np.uint8)
            mask[rows - r0, cols - c0] = True
            self.ego_box, self.ego_crop, self.ego_crop_mask = (r0, r1, c0, c1), crop, mask

    def paint_ego(self, image: np.ndarray, ids: np.ndarray, light: float, ego_id: int) -> None:
        """Overwrite the ego body's pixels: colour x ``light`` into ``image``, ``ego_id`` into ``ids``."""
        if self.ego_crop is None:
            return
        r0, r1, c0, c1 = self.ego_box
        lit = cv2.multiply(self.ego_crop, (2.0 * light,) * 3 + (0.0,))
        np.copyto(image[r0:r1, c0:c1], lit, where=self.ego_crop_mask[..., None])
        np.copyto(ids[r0:r1, c0:c1], np.uint16(ego_id), where=self.ego_crop_mask)

    @property
    def size(self) -> tuple[int, int]:
        return self.cam.image_size


def _levels(xy: np.ndarray, foot: np.ndarray, spec: AtlasSpec, first: int, count: int, bias: int = 0) -> np.ndarray:
    """Per point the atlas level: fine enough for the footprint, coarse enough to hold the point."""
    base = spec.levels[first]
    lvl = np.clip(np.floor(np.log2(np.maximum(foot, 1e-9) / base) + 0.5).astype(int) + bias, 0, count - 1)
    far = np.abs(xy).max(axis=1)
    for k in range(count):
        lvl = np.where((lvl == k) & (far > spec.half_m(first + k)), k + 1, lvl)
    return np.minimum(lvl, count - 1) + first


def _footprint(points: np.ndarray, h: int, w: int) -> np.ndarray:
    grid = points.reshape(h, w, 2)
    du = np.linalg.norm(np.diff(grid, axis=1, append=grid[:, -1:]), axis=2)
    dv = np.linalg.norm(np.diff(grid, axis=0, append=grid[-1:]), axis=2)
    return np.nan_to_num(np.maximum(du, dv), nan=1e3).ravel()


def build_lut(cam: RigCamera, spec: AtlasSpec, ceiling_h: float, ego_colour, lighting: str,
              gloss: float = GLOSS) -> CameraLut:
    w, h = cam.image_size
    v, u = np.mgrid[0:h, 0:w]
    px = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    rays_cam = unproject_fast(cam.model, px)
    o, d = cam.T_ego_cam[:3, 3].copy(), rays_cam @ cam.T_ego_cam[:3, :3].T
    valid = np.all(np.isfinite(d), axis=1)
    d = np.where(valid[:, None], d, np.array([0.0, 0.0, 1.0]))
    towards = np.flatnonzero(valid & (d @ (np.array([0.0, 0.0, 0.8]) - o) > 0))
    t_body = np.full(len(d), np.inf)
    n_body = np.zeros((len(d), 3))
    t_body[towards], n_body[towards] = _ray_boxes(o, d[towards], EGO_BOXES)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[:, 2] < -1e-6, -o[2] / d[:, 2], np.inf)
        t_ceil = np.where(d[:, 2] > 1e-6, (ceiling_h - o[2]) / d[:, 2], np.inf)
    body = valid & (t_body < np.minimum(t_floor, t_ceil))
    far = spec.half_m(GROUND_LEVELS - 1)
    p_floor = o[:2] + d[:, :2] * np.where(np.isfinite(t_floor), t_floor, 0.0)[:, None]
    p_ceil = o[:2] + d[:, :2] * np.where(np.isfinite(t_ceil), t_ceil, 0.0)[:, None]
    # beyond the coarsest window the floor/ceiling point is pulled back onto its edge (walls hide it
    # anyway; this only avoids holes near the horizon)
    floor = valid & ~body & np.isfinite(t_floor)
    ceil = valid & ~body & ~floor & np.isfinite(t_ceil)
    far_c = spec.half_m(len(spec.levels) - 1)
    p_floor = np.where(floor[:, None], p_floor * np.minimum(1.0, far / np.maximum(np.abs(p_floor).max(axis=1), 1e-9))[:, None],
                       p_floor)
    p_ceil = np.where(ceil[:, None], p_ceil * np.minimum(1.0, far_c / np.maximum(np.abs(p_ceil).max(axis=1), 1e-9))[:, None],
                      p_ceil)
    # atlas coordinates of floor and ceiling pixels
    mx = np.full(len(d), 0.0, np.float32)
    my = np.full(len(d), spec.black_row + 0.5, np.float32)
    fi, ci = np.flatnonzero(floor), np.flatnonzero(ceil)
    lf = _levels(p_floor[fi], _footprint(p_floor, h, w)[fi], spec, 0, GROUND_LEVELS)
    lc = _levels(p_ceil[ci], _footprint(p_ceil, h, w)[ci], spec, GROUND_LEVELS, CEIL_LEVELS)
    for idx, pts, lv in ((fi, p_floor, lf), (ci, p_ceil, lc)):
        for k in np.unique(lv):
            sel = idx[lv == k]
            a = spec.to_atlas(pts[sel], int(k))
            mx[sel], my[sel] = a[:, 0], a[:, 1]
    maps = cv2.convertMaps(mx.reshape(h, w), my.reshape(h, w), cv2.CV_16SC2)
    # mirror of the ceiling in the glossy floor: continue the reflected ray (dz -> -dz) to the ceiling
    df = d[fi]
    t_m = ceiling_h / np.maximum(-df[:, 2], 1e-6)
    mirror = p_floor[fi] + df[:, :2] * t_m[:, None]
    inside = np.abs(mirror).max(axis=1) < spec.half_m(len(spec.levels) - 1)
    mmx = np.zeros(len(d), np.float32)
    mmy = np.full(len(d), spec.black_row + 0.5, np.float32)
    # the reflection is blurry (glossy, not a mirror): sample one level coarser than the footprint
    lm = _levels(mirror, _footprint(p_floor, h, w)[fi] * 4, spec, GROUND_LEVELS, CEIL_LEVELS, bias=1)
    for k in np.unique(lm):
        sel = np.flatnonzero((lm == k) & inside)
        a = spec.to_atlas(mirror[sel], int(k))
        mmx[fi[sel]], mmy[fi[sel]] = a[:, 0], a[:, 1]
    # the reflection is blurry: at >= 640 px it is sampled at half resolution and upscaled
    half = w >= 640
    mmx2, mmy2 = mmx.reshape(h, w), mmy.reshape(h, w)
    if half:
        mmx2, mmy2 = np.ascontiguousarray(mmx2[::2, ::2]), np.ascontiguousarray(mmy2[::2, ::2])
    mirror_maps = cv2.convertMaps(mmx2, mmy2, cv2.CV_16SC2)
    cos_i = np.clip(-df[:, 2], 0, 1)
    mw = np.zeros(len(d), np.float32)
    mw[fi] = gloss * (0.2 + 0.8 * (1 - cos_i) ** 3)
    # ego contact shadow (ambient occlusion) and, at night, headlight / reversing-light pools
    fx, fy = p_floor[fi, 0], p_floor[fi, 1]
    dist = np.hypot(np.maximum(np.abs(fx) - 2.3, 0), np.maximum(np.abs(fy) - 0.95, 0))
    gain = 1.0 - 0.45 * np.exp(-dist / 0.35)
    if lighting == "night":
        head = np.exp(-(((fx - 6.0) / 4.5) ** 2) - (fy / (1.2 + 0.35 * np.maximum(fx - 2.3, 0))) ** 2) * (fx > 2.2)
        rev = 0.4 * np.exp(-(((fx + 3.5) / 1.8) ** 2) - (fy / 1.4) ** 2) * (fx < -2.2)
        gain = gain * (1.0 + 2.5 * head + rev)
    fg = np.full(len(d), 1.0, np.float32)
    fg[fi] = gain
    floor_gain = fg.reshape(h, w)
    mirror_gain = np.repeat(np.clip(mw * 255, 0, 255).astype(np.uint8).reshape(h, w, 1), 3, axis=2)
    # ego body shading: colour x (ambient + top light + a sky-like gradient)
    bi = np.flatnonzero(body)
    nb = n_body[bi]
    shade = 0.5 + 0.4 * np.clip(nb[:, 2], 0, 1) + 0.15 * np.abs(nb[:, 1]) + 0.25 * np.clip(-d[bi, 2], 0, 1)
    ego_rgb = np.clip(np.asarray(ego_colour, np.float32)[None] * shade[:, None] + 0.05, 0, 1).astype(np.float32)
    theta = np.arccos(np.clip(np.nan_to_num(rays_cam[:, 2], nan=-1.0), -1, 1))
    tmax = getattr(cam.model, "max_theta_rad", np.deg2rad(95))
    vig = (1.0 - 0.45 * np.clip(theta / tmax, 0, 1) ** 2.2).reshape(h, w).astype(np.float32)
    return CameraLut(cam, valid.reshape(h, w), maps, mirror_maps, floor_gain, mirror_gain, bi.astype(np.int64),
                     ego_rgb, vig, floor.reshape(h, w), subdiv=max(4, int(round(w / 110))))


def render_static(lut: CameraLut, atlas: np.ndarray) -> np.ndarray:
    """Floor (with the ceiling mirrored in it) and ceiling: (H, W, 3) uint8. ``lut.floor_gain`` is
    applied later, together with the vignette (``photometric.CameraEffects``)."""
    base = cv2.remap(atlas, lut.maps[0], lut.maps[1], cv2.INTER_LINEAR)
    mir = cv2.remap(atlas, lut.mirror_maps[0], lut.mirror_maps[1], cv2.INTER_LINEAR)
    if mir.shape[:2] != base.shape[:2]:
        mir = cv2.resize(mir, (base.shape[1], base.shape[0]), interpolation=cv2.INTER_LINEAR)
    # the floor light gain (ego shadow, headlights) is applied with the vignette by the camera effects
    return cv2.add(base, cv2.multiply(mir, lut.mirror_gain, scale=1.0 / 255))


# -------------------------------------------------------------------------------- solids
def _project_faces(lut: CameraLut, fs: FaceSet, T_world_ego: np.ndarray):
    """Front-facing faces inside the FOV: (face indices (m,), pixel polygons (m, 4n, 2))."""
    cam = lut.cam
    T_world_cam = T_world_ego @ cam.T_ego_cam
    cam_w = T_world_cam[:3, 3]
    front = np.einsum("ij,ij->i", fs.normals, cam_w - fs.centres) > 1e-9
    idx = np.flatnonzero(front)
    if not len(idx):
        return idx, np.zeros((0, 4 * lut.subdiv, 2))
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    pts = fs.boundary[idx].reshape(-1, 3)
    pc = (pts - t) @ R
    if isinstance(cam.model, FisheyeCamera):
        theta = np.arctan2(np.hypot(pc[:, 0], pc[:, 1]), pc[:, 2]).reshape(len(idx), -1)
        keep = (theta <= cam.model.max_theta_rad + 0.02).any(axis=1)
    else:
        keep = np.ones(len(idx), bool)
    uv = project_clamped(cam.model, pc).reshape(len(idx), -1, 2)
    keep &= np.all(np.isfinite(uv), axis=(1, 2))
    return idx[keep], uv[keep]


def draw_faces(lut: CameraLut, fs: FaceSet, T_world_ego: np.ndarray, image: np.ndarray, ids: np.ndarray,
               colours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill the visible faces of ``fs`` far to near (by part) into ``image`` ((H, W, 3) uint8;
    ``colours`` (F, 3) uint8) and ``ids`` ((H, W) uint16 object ids). One fill per face, into a
    face-index buffer; colours and ids are then gathered from it.
    Returns the drawn face indices (m,) and their pixel polygons (m, 4n, 2)."""
    idx, uv = _project_faces(lut, fs, T_world_ego)
    if not len(idx):
        return idx, uv
    cam_w = (T_world_ego @ lut.cam.T_ego_cam)[:3, 3]
    part_d = np.linalg.norm(fs.part_centroids - cam_w, axis=1) + fs.part_bias
    order = np.lexsort((idx, -part_d[fs.part[idx]]))
    polys = np.round(uv * 16).astype(np.int32)
    w, h = lut.size
    if w >= 640:  # big images: filling colour and id directly beats gathering through a face buffer
        for j in order:
            f = idx[j]
            cv2.fillPoly(image, [polys[j]], colours[f].tolist(), lineType=cv2.LINE_8, shift=4)
            oid = int(fs.object_id[f])
            cv2.fillPoly(ids, [polys[j]], oid if oid else SCENERY_ID, lineType=cv2.LINE_8, shift=4)
        return idx, uv
    fbuf = np.full((h, w), -1, np.int32)
    for j in order:
        cv2.fillPoly(fbuf, [polys[j]], int(j), lineType=cv2.LINE_8, shift=4)
    hit = fbuf >= 0
    face = idx[fbuf[hit]]
    image[hit] = colours[face]
    oid = fs.object_id[face]
    ids[hit] = np.where(oid > 0, oid, SCENERY_ID)
    return idx, uv


def silhouette_box(lut: CameraLut, uv_faces: np.ndarray, part_of_face: np.ndarray) -> tuple[np.ndarray, int] | None:
    """An object's full (unoccluded, amodal) silhouette from its projected front faces (m, 4n, 2),
    rasterised alone inside the lens FOV: (box XYXY (4,) float32 of its pixels, edges at centre +-0.5,
    pixel count), or None when it misses the image. ``part_of_face`` is
    kept for callers that group faces by part."""
    if not len(uv_faces):
        return None
    w, h = lut.size
    pts = uv_faces.reshape(-1, 2)
    x0, y0 = np.clip(pts.min(axis=0), -0.5, [w - 0.5, h - 0.5])
    x1, y1 = np.clip(pts.max(axis=0), -0.5, [w - 0.5, h - 0.5])
    if x1 - x0 < 1 or y1 - y0 < 1:
        return None
    c0, r0 = max(int(np.floor(x0)), 0), max(int(np.floor(y0)), 0)
    c1, r1 = min(int(np.ceil(x1)), w - 1), min(int(np.ceil(y1)), h - 1)
    mask = np.zeros((r1 - r0 + 1, c1 - c0 + 1), np.uint8)
    off = np.array([c0, r0], np.float32)
    polys = np.round((uv_faces - off) * 16).astype(np.int32)
    for q in polys:  # one call per face: a multi-polygon fillPoly uses the even-odd rule
        cv2.fillPoly(mask, [q], 1, lineType=cv2.LINE_8, shift=4)
    mask &= lut.valid[r0 : r1 + 1, c0 : c1 + 1].astype(np.uint8)
    rows, cols = np.nonzero(mask)
    if not len(rows):
        return None
    # the box of the rasterised silhouette (pixel edges), i.e. exactly what the renderer fills
    return np.array([c0 + cols.min() - 0.5, r0 + rows.min() - 0.5, c0 + cols.max() + 0.5, r0 + rows.max() + 0.5],
                    np.float32), int(len(rows))

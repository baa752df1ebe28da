"""Importers for the real surround-view calibration layouts in ``shared/realdata`` (see docs/rig.md).

``import_rig(folder)`` recognises the layout from the folder's files and returns an
:class:`ImportedRig`: a :class:`~linemark.geometry.rig.Rig` in the LineMark ego frame plus the
source's own BEV layout as a :class:`~linemark.geometry.bev.BevSpec`, so a stitch in that layout
can be compared with the source's BEV pixel for pixel.

| layout | files | intrinsics | pose |
|---|---|---|---|
| ``neozhaoliang_svs`` | ``yaml/{front,back,left,right}.yaml`` (OpenCV FileStorage) [+ ``bev_params.yaml``] | fisheye K, D | recovered from ``project_matrix`` (H ~ K [r1 r2 t]) |
| ``dyfcalid_garage`` | ``data/<cam>/camera_<cam>_{K,D,H}.npy`` | fisheye K, D | recovered from H (metric scale assumed) |
| ``pjlab_fisheye_road`` | ``calibration.yaml`` with ``T_camera_from_ground`` | fisheye K, D | given (units: decimetres, assumed) |
| ``pjlab_ocam_garage`` | ``intrinsic/*.json``, ``extrinsic/*.json`` [+ ``bev_params.yaml``] | OCam | given, per-camera plane height |

Where a source has only a ground homography, we recover a rigid pose from it (H ~ K [r1 r2 t]),
refine it on the ground the homography was fitted on, and by default let fx, fy, cx, cy move too,
because an 8-DoF homography fitted to clicked points is not exactly a rigid camera with the given K
(``refine_intrinsics=False`` keeps K). The remaining RMS disagreement with the source's mapping is
``ImportedRig.residual_px`` (BEV pixels of the source layout). Units and origins that the sources do
not state are assumptions, listed in docs/rig.md.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from linemark.errors import CalibrationError
from linemark.geometry.bev import BevSpec
from linemark.geometry.camera import FisheyeCamera, OcamCamera
from linemark.geometry.homography import (
    pose_from_ground_homography,
    refine_fisheye_to_pixels,
    refine_pose_to_homography,
)
from linemark.geometry.rig import CameraName, EgoFootprint, Rig, RigCamera
from linemark.geometry.transforms import inv_T, make_T

_NAMES = {"front": CameraName.FRONT, "back": CameraName.REAR, "rear": CameraName.REAR,
          "left": CameraName.LEFT, "right": CameraName.RIGHT}
_UPSTREAM = ("front", "back", "left", "right")

# neozhaoliang surround_view/param_settings.py defaults (used when bev_params.yaml is absent)
_NEO_DEFAULTS: dict[str, Any] = {
    "total_w": 1200, "total_h": 1600, "car_rect": {"xl": 500, "xr": 700, "yt": 550, "yb": 1050},
    "shift_w": 300, "shift_h": 300, "inn_shift_w": 20, "inn_shift_h": 50,
    "project_shapes": {"front": [1200, 550], "back": [1200, 550], "left": [1600, 500], "right": [1600, 500]},
}
_NEO_M_PER_PX = 0.01  # upstream doc: 1 BEV pixel = 1 cm
# dyfcalid: the upstream records no metric scale. We assume 1 BEV px = 1 cm (see docs/rig.md).
_DYF_M_PER_PX = 0.01
# pjlab run_avm.cpp bev2ground heights for the ocam samples (used when bev_params.yaml is absent)
_OCAM_HEIGHTS = {"Front": 6.07826, "Left": 6.25217, "Back": 6.31014, "Right": 6.28116}
# R_ground_ego for the pjlab road ground frame (X right, Y forward, Z up): X = -y, Y = x, Z = z
_A_ROAD = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
# R_bev_ego for the pjlab ocam virtual top-down frame (X right = -y, Y down the image = -x, Z down)
_A_OCAM = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class ImportedRig:
    """An imported calibration: the rig, the source's native BEV layout and its sample frame."""

    rig: Rig
    bev: BevSpec
    kind: str
    images: dict[CameraName, Path] = field(default_factory=dict)
    residual_px: dict[str, float] = field(default_factory=dict)
    notes: str = ""


# ------------------------------------------------------------------------------------------ helpers
def _matrix(value: Any, path: Path, fld: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: field '{fld}' is not numeric") from None
    if arr.size == int(np.prod(shape)) and arr.shape != shape and len(shape) == 1:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise CalibrationError(f"{path}: field '{fld}' must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{path}: field '{fld}' contains NaN or inf")
    return arr


def _need(path: Path) -> Path:
    if not path.is_file():
        raise CalibrationError(f"{path}: file not found")
    return path


def _load_yaml(path: Path) -> dict[str, Any]:
    try:
        d = yaml.safe_load(_need(path).read_text())
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(d, dict):
        raise CalibrationError(f"{path}: expected a mapping at the top level")
    return d


def _load_json(path: Path) -> dict[str, Any]:
    try:
        d = json.loads(_need(path).read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(d, dict) or len(d) != 1 or not isinstance(next(iter(d.values())), dict):
        raise CalibrationError(f"{path}: expected one top-level object holding 'param'")
    return next(iter(d.values()))


def _get(d: dict[str, Any], path: Path, *keys: str) -> Any:
    cur: Any = d
    for i, k in enumerate(keys):
        if not isinstance(cur, dict) or k not in cur:
            raise CalibrationError(f"{path}: missing field '{'.'.join(keys[: i + 1])}'")
        cur = cur[k]
    return cur


def _fs_matrix(fs: cv2.FileStorage, path: Path, key: str, shape: tuple[int, ...]) -> np.ndarray:
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        raise CalibrationError(f"{path}: missing field '{key}'")
    return _matrix(node.mat(), path, key, shape)


def _bev_to_ground(spec: BevSpec) -> np.ndarray:
    """(3, 3) homography ego ground (x, y, 1) metres -> BEV pixel (u, v, 1)."""
    m = spec.m_per_px
    return np.array([[0.0, -1.0 / m, spec.ego_u], [-1.0 / m, 0.0, spec.ego_v], [0.0, 0.0, 1.0]])


def _pose_from_h(G: np.ndarray, K_new: np.ndarray, spec: BevSpec, undist_size: tuple[int, int],
                 region_bev: np.ndarray, model: FisheyeCamera, refine_intrinsics: bool = True
                 ) -> tuple[FisheyeCamera, np.ndarray, float]:
    """Recover (model, T_cam_ego) from G (ego ground metres -> undistorted pixels with K_new).

    ``region_bev`` (N, 2) BEV pixels the camera covers; those that land inside the undistorted image
    and in front of the camera fit the pose: first H ~ K [r1 r2 t] and a 6-DoF refinement, then a
    joint refinement with fx, fy, cx, cy against the raw pixels the source's own pipeline
    (homography + fisheye undistortion) samples. Returns (model, T_cam_ego, RMS ground error in BEV px)."""
    B = _bev_to_ground(spec)
    ground = (np.linalg.inv(B) @ np.c_[region_bev, np.ones(len(region_bev))].T).T[:, :2]
    img = (G @ np.c_[ground, np.ones(len(ground))].T).T
    inside = np.abs(img[:, 2]) > 1e-12
    if inside.any() and np.median(img[inside, 2]) < 0:  # H is defined up to scale, sign included
        G, img = -G, -img
    w, h = undist_size
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = img[:, :2] / img[:, 2:3]
    ok = (img[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    if ok.sum() < 8:
        raise CalibrationError("homography maps (almost) none of the camera's BEV region into its image")
    M = np.linalg.inv(K_new) @ G
    T0 = pose_from_ground_homography(M, ground[ok])
    T, _ = refine_pose_to_homography(T0, M, ground[ok])
    g = ground[ok]
    n = (M @ np.c_[g, np.ones(len(g))].T).T
    target = model.project(n / n[:, 2:3])
    fin = np.all(np.isfinite(target), axis=1)
    model2, T2 = (refine_fisheye_to_pixels(model, T, g[fin], target[fin])[:2] if refine_intrinsics else (model, T))
    # residual on the ground: where the source's pipeline would put the raw pixels we sample
    px = model2.project(np.c_[g, np.zeros(len(g))] @ T2[:3, :3].T + T2[:3, 3])
    rays = model.unproject(px)
    back = (np.linalg.inv(M) @ (rays / rays[:, 2:3]).T).T
    back = back[:, :2] / back[:, 2:3]
    rms = float(np.sqrt(np.nanmean(np.sum((back - g) ** 2, axis=1)))) / spec.m_per_px
    return model2, T2, rms


def _grid(x0: float, x1: float, y0: float, y1: float, n: int = 40) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return np.stack([u.ravel(), v.ravel()], axis=1)


def _recentred(T_cam_ego0: dict[CameraName, np.ndarray], spec0: BevSpec
               ) -> tuple[dict[CameraName, np.ndarray], BevSpec, EgoFootprint]:
    """Move the ego origin to the centre of the camera centres' bounding box (ego convention: the
    footprint centre) and take that box as the footprint; the BEV keeps its pixels."""
    centres = np.array([inv_T(T)[:3, 3] for T in T_cam_ego0.values()])
    lo, hi = centres[:, :2].min(axis=0), centres[:, :2].max(axis=0)
    o = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
    T_old_new = make_T(np.eye(3), o)
    cams = {n: T @ T_old_new for n, T in T_cam_ego0.items()}
    u0, v0 = spec0.ego_to_bev_px(o[None])[0]
    spec = BevSpec(spec0.height_px, spec0.width_px, spec0.m_per_px, ego_u=float(u0), ego_v=float(v0))
    return cams, spec, EgoFootprint(float(hi[0] - lo[0]), float(hi[1] - lo[1]))


def _rig(name: str, models: dict[CameraName, Any], T_cam_ego: dict[CameraName, np.ndarray],
         footprint: EgoFootprint, source: dict[str, Any]) -> Rig:
    cams = {n: RigCamera(n, models[n], inv_T(T_cam_ego[n])) for n in models}
    return Rig(cams, name=name, footprint=footprint, source=source)


# ------------------------------------------------------------------------------------------ layouts
def _on_cloth(bev_px: np.ndarray, p: dict[str, Any]) -> np.ndarray:
    """(N,) bool: BEV pixels on neozhaoliang's calibration cloth (outer rect minus the inner one)."""
    u, v = bev_px[:, 0], bev_px[:, 1]
    c = p["car_rect"]
    outer = ((u >= p["shift_w"]) & (u <= p["total_w"] - p["shift_w"])
             & (v >= p["shift_h"]) & (v <= p["total_h"] - p["shift_h"]))
    inner = ((u > c["xl"] - p["inn_shift_w"]) & (u < c["xr"] + p["inn_shift_w"])
             & (v > c["yt"] - p["inn_shift_h"]) & (v < c["yb"] + p["inn_shift_h"]))
    return outer & ~inner


def _import_neozhaoliang(src: Path, refine_intrinsics: bool = True) -> ImportedRig:
    params = dict(_NEO_DEFAULTS)
    if (src / "bev_params.yaml").is_file():
        params.update({k: v for k, v in _load_yaml(src / "bev_params.yaml").items() if k in _NEO_DEFAULTS})
    tw, th = int(params["total_w"]), int(params["total_h"])
    car = params["car_rect"]
    spec = BevSpec(th, tw, _NEO_M_PER_PX)
    # BEV pixel -> the camera's projected (pre-flip) image, upstream step 3 inverted
    flips = {"front": np.eye(3),
             "back": np.array([[-1.0, 0, tw - 1], [0, -1, th - 1], [0, 0, 1]]),
             "left": np.array([[0.0, -1, th - 1], [1, 0, 0], [0, 0, 1]]),
             "right": np.array([[0.0, 1, 0], [-1, 0, tw - 1], [0, 0, 1]])}
    B = _bev_to_ground(spec)
    models, poses, resid, images, K_src = {}, {}, {}, {}, {}
    for up in _UPSTREAM:
        path = _need(src / "yaml" / f"{up}.yaml")
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except cv2.error:
            raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file") from None
        if not fs.isOpened():
            raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file")
        K = _fs_matrix(fs, path, "camera_matrix", (3, 3))
        D = _fs_matrix(fs, path, "dist_coeffs", (4, 1)).reshape(4)
        res = _fs_matrix(fs, path, "resolution", (2, 1)).reshape(2).astype(int)
        P = _fs_matrix(fs, path, "project_matrix", (3, 3))
        sxy = _fs_matrix(fs, path, "scale_xy", (2, 1)).reshape(2)
        dxy = _fs_matrix(fs, path, "shift_xy", (2, 1)).reshape(2)
        fs.release()
        name = _NAMES[up]
        K_new = K.copy()
        K_new[0, 0] *= sxy[0]
        K_new[1, 1] *= sxy[1]
        K_new[0, 2] += dxy[0]
        K_new[1, 2] += dxy[1]
        if abs(np.linalg.det(P)) < 1e-12:
            raise CalibrationError(f"{path}: field 'project_matrix' is singular")
        F = flips[up]
        pw, ph = params["project_shapes"][up]
        gp = _grid(0, pw - 1, 0, ph - 1, 60)
        region = (np.linalg.inv(F) @ np.c_[gp, np.ones(len(gp))].T).T[:, :2]
        # fit where the homography was clicked: the calibration cloth (outer minus inner rectangle)
        region = region[_on_cloth(region, params)]
        G = np.linalg.inv(P) @ F @ B
        model = FisheyeCamera.from_K_D(K, D, (int(res[0]), int(res[1])), name=name.value)
        K_src[name] = K
        try:
            models[name], poses[name], resid[name.value] = _pose_from_h(
                G, K_new, spec, (int(res[0]), int(res[1])), region, model, refine_intrinsics)
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: field 'project_matrix': {exc}") from None
        images[name] = src / "images" / f"{up}.png"
    fp = EgoFootprint((car["yb"] - car["yt"]) * spec.m_per_px, (car["xr"] - car["xl"]) * spec.m_per_px)
    source = {"kind": "neozhaoliang_svs", "folder": src.name, "pose": "recovered from project_matrix",
              "intrinsics": _refined_note(models, K_src, refine_intrinsics),
              "bev": _spec_dict(spec)}
    return ImportedRig(_rig("neozhaoliang_svs", models, poses, fp, source), spec, "neozhaoliang_svs", images, resid,
                       "pose recovered from the ground homography; 1 BEV px = 1 cm")


def _import_dyfcalid(src: Path, refine_intrinsics: bool = True) -> ImportedRig:
    data = src / "data"
    spec = BevSpec(1000, 1000, _DYF_M_PER_PX)
    B = _bev_to_ground(spec)
    car_w, car_h = 250, 400
    models, poses, resid, images, K_src = {}, {}, {}, {}, {}
    half = np.array([car_w / 2, car_h / 2])
    for up in _UPSTREAM:
        name = _NAMES[up]
        arrs = {}
        for key, shape in (("K", (3, 3)), ("D", (4,)), ("H", (3, 3))):
            path = _need(data / up / f"camera_{up}_{key}.npy")
            try:
                raw = np.load(path, allow_pickle=False)
            except (ValueError, OSError):
                raise CalibrationError(f"{path}: not a readable .npy array") from None
            arrs[key] = _matrix(raw.reshape(-1) if key == "D" else raw, path, key, shape)
        img_path = data / up / f"{up}.jpg"
        size = (1280, 1024)
        if img_path.is_file():
            im = cv2.imread(str(img_path), cv2.IMREAD_REDUCED_GRAYSCALE_8)
            if im is not None:
                size = (im.shape[1] * 8, im.shape[0] * 8)
        K, D, H = arrs["K"], arrs["D"], arrs["H"]
        K_new = K.copy()
        K_new[0, 2], K_new[1, 2] = size[0], size[1]  # upstream: size scale 2, principal point at the centre
        if abs(np.linalg.det(H)) < 1e-12:
            raise CalibrationError(f"{data / up}/camera_{up}_H.npy: field 'H' is singular")
        # the camera's side of the BEV, outside the car box
        c = np.array([spec.ego_u, spec.ego_v])
        box = {"front": (0, 999, 0, c[1] - half[1]), "back": (0, 999, c[1] + half[1], 999),
               "left": (0, c[0] - half[0], 0, 999), "right": (c[0] + half[0], 999, 0, 999)}[up]
        G = np.linalg.inv(H) @ B
        model = FisheyeCamera.from_K_D(K, D, size, name=name.value)
        K_src[name] = K
        try:
            models[name], poses[name], resid[name.value] = _pose_from_h(
                G, K_new, spec, (2 * size[0], 2 * size[1]), _grid(*box), model, refine_intrinsics)
        except CalibrationError as exc:
            raise CalibrationError(f"{data / up}/camera_{up}_H.npy: field 'H': {exc}") from None
        images[name] = img_path
    fp = EgoFootprint(car_h * spec.m_per_px, car_w * spec.m_per_px)
    source = {"kind": "dyfcalid_garage", "folder": src.name, "pose": "recovered from H",
              "intrinsics": _refined_note(models, K_src, refine_intrinsics),
              "scale": f"assumed {_DYF_M_PER_PX} m per BEV px (not recorded upstream)", "bev": _spec_dict(spec)}
    return ImportedRig(_rig("dyfcalid_garage", models, poses, fp, source), spec, "dyfcalid_garage", images, resid,
                       f"metric scale assumed: {_DYF_M_PER_PX} m per upstream BEV px")


def _import_pjlab_road(src: Path, unit_m: float = 0.1) -> ImportedRig:
    path = src / "calibration.yaml"
    d = _load_yaml(path)
    KG = _matrix(_get(d, path, "bev", "K_G"), path, "bev.K_G", (3, 3))
    size = _get(d, path, "bev", "size")
    if KG[0, 0] <= 0 or KG[1, 1] >= 0 or abs(KG[0, 0] + KG[1, 1]) > 1e-9 * KG[0, 0]:
        raise CalibrationError(f"{path}: field 'bev.K_G' must be [[f, 0, cx], [0, -f, cy], [0, 0, 1]]")
    spec0 = BevSpec(int(size[1]), int(size[0]), unit_m / KG[0, 0], ego_u=float(KG[0, 2]), ego_v=float(KG[1, 2]))
    wh = _get(d, path, "image_size")
    models, poses0, images = {}, {}, {}
    for up in ("Front", "Back", "Left", "Right"):
        name = _NAMES[up.lower()]
        c = _get(d, path, "cameras", up)
        K = _matrix(_get(c, path, "K"), path, f"cameras.{up}.K", (3, 3))
        D = _matrix(_get(c, path, "D"), path, f"cameras.{up}.D", (4,))
        T_cg = _matrix(_get(c, path, "T_camera_from_ground"), path, f"cameras.{up}.T_camera_from_ground", (4, 4))
        T = np.eye(4)
        T[:3, :3] = T_cg[:3, :3] @ _A_ROAD
        T[:3, 3] = T_cg[:3, 3] * unit_m
        try:
            models[name] = FisheyeCamera.from_K_D(K, D, (int(wh[0]), int(wh[1])), name=name.value)
            RigCamera(name, models[name], inv_T(T))
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: cameras.{up}: {exc}") from None
        poses0[name] = T
        images[name] = src / str(c.get("image", f"imgs/{up}.jpg"))
    poses, spec, fp = _recentred(poses0, spec0)
    source = {"kind": "pjlab_fisheye_road", "folder": src.name, "unit": f"{unit_m} m (assumed decimetres)",
              "bev": _spec_dict(spec)}
    return ImportedRig(_rig("pjlab_fisheye_road", models, poses, fp, source), spec, "pjlab_fisheye_road", images,
                       notes="extrinsic unit assumed to be decimetres; footprint = box of the camera centres")


def _import_pjlab_ocam(src: Path, unit_m: float = 0.5) -> ImportedRig:
    heights, KG, size = dict(_OCAM_HEIGHTS), np.array([[250.0, 0, 500], [0, 250, 500], [0, 0, 1]]), (1000, 1000)
    bp = src / "bev_params.yaml"
    if bp.is_file():
        b = _load_yaml(bp)
        heights = {k: float(v) for k, v in _get(b, bp, "bev", "height").items()}
        KG = _matrix(_get(b, bp, "bev", "K_G"), bp, "bev.K_G", (3, 3))
        size = tuple(_get(b, bp, "bev", "size"))
    if KG[0, 0] <= 0 or abs(KG[0, 0] - KG[1, 1]) > 1e-9 * KG[0, 0]:
        raise CalibrationError(f"{bp}: field 'bev.K_G' must have equal positive focal lengths")
    f_g = KG[0, 0]
    m_per_px = float(np.mean(list(heights.values()))) / f_g * unit_m
    spec0 = BevSpec(int(size[1]), int(size[0]), m_per_px, ego_u=float(KG[0, 2]), ego_v=float(KG[1, 2]))
    models, poses0, images = {}, {}, {}
    for up in ("Front", "Back", "Left", "Right"):
        name = _NAMES[up.lower()]
        ip, ep = src / "intrinsic" / f"{up}.json", src / "extrinsic" / f"{up}.json"
        intr, extr = _load_json(ip), _load_json(ep)
        ck = _matrix(_get(intr, ip, "param", "cam_K", "data"), ip, "param.cam_K", (3, 3))
        inv = _matrix(_get(intr, ip, "param", "cam_dist", "data"), ip, "param.cam_dist", (1, 11)).reshape(-1)
        wh = (int(_get(intr, ip, "param", "img_dist_w")), int(_get(intr, ip, "param", "img_dist_h")))
        T_cb = _matrix(_get(extr, ep, "param", "sensor_calib", "data"), ep, "param.sensor_calib", (4, 4))
        if up not in heights:
            raise CalibrationError(f"{bp}: missing field 'bev.height.{up}'")
        # P_bev = k (A p_ego + (0, 0, m f)) with k = h / (m f): projection is scale-free, so the
        # camera sees the ego ground through a rigid pose with translation t / k (docs/rig.md).
        k = heights[up] / (m_per_px / unit_m * f_g)
        T = np.eye(4)
        T[:3, :3] = T_cb[:3, :3] @ _A_OCAM
        T[:3, 3] = (T_cb[:3, :3] @ np.array([0, 0, heights[up]]) + T_cb[:3, 3]) / k * unit_m
        try:
            models[name] = OcamCamera(c=ck[0, 0], d=ck[0, 1], e=ck[1, 0], cx=ck[0, 2], cy=ck[1, 2],
                                      invpol=tuple(inv), image_size=wh, name=name.value)
            RigCamera(name, models[name], inv_T(T))
        except CalibrationError as exc:
            raise CalibrationError(f"{ep}: {exc}") from None
        poses0[name] = T
        images[name] = src / "imgs" / f"{up}.png"
    poses, spec, fp = _recentred(poses0, spec0)
    source = {"kind": "pjlab_ocam_garage", "folder": src.name, "unit": f"{unit_m} m (inferred from the ego car size)", "bev": _spec_dict(spec)}
    return ImportedRig(_rig("pjlab_ocam_garage", models, poses, fp, source), spec, "pjlab_ocam_garage", images,
                       notes="per-camera plane heights folded into the poses; footprint = box of the camera centres")


def _refined_note(models: dict[CameraName, FisheyeCamera], K_src: dict[CameraName, np.ndarray],
                  refined: bool) -> dict[str, Any]:
    """Provenance: the source's K per camera and how the pose fit changed it."""
    out: dict[str, Any] = {"refined_with_pose": refined}
    for n, m in models.items():
        K = K_src[n]
        out[n.value] = {"K_source": K.tolist(), "fx_change_pct": 100 * (m.fx / K[0, 0] - 1),
                        "fy_change_pct": 100 * (m.fy / K[1, 1] - 1), "cx_shift_px": m.cx - K[0, 2],
                        "cy_shift_px": m.cy - K[1, 2]}
    return out


def _spec_dict(spec: BevSpec) -> dict[str, Any]:
    return {"height_px": spec.height_px, "width_px": spec.width_px, "m_per_px": float(spec.m_per_px),
            "ego_u": float(spec.ego_u), "ego_v": float(spec.ego_v)}


def native_bev(rig: Rig) -> BevSpec | None:
    """The source BEV layout an importer stored in ``rig.source['bev']``, if any."""
    b = rig.source.get("bev") if isinstance(rig.source, dict) else None
    if not isinstance(b, dict):
        return None
    return BevSpec(int(b["height_px"]), int(b["width_px"]), float(b["m_per_px"]),
                   ego_u=float(b["ego_u"]), ego_v=float(b["ego_v"]))


LAYOUTS = {
    "neozhaoliang_svs": (_import_neozhaoliang, "yaml/front.yaml (OpenCV FileStorage with project_matrix)"),
    "dyfcalid_garage": (_import_dyfcalid, "data/front/camera_front_H.npy (+ _K, _D)"),
    "pjlab_fisheye_road": (_import_pjlab_road, "calibration.yaml with cameras.*.T_camera_from_ground"),
    "pjlab_ocam_garage": (_import_pjlab_ocam, "intrinsic/Front.json + extrinsic/Front.json"),
}


def detect_layout(src: str | os.PathLike) -> str:
    """Which layout ``src`` holds, from its files; CalibrationError listing what was looked for."""
    p = Path(src)
    if not p.is_dir():
        raise CalibrationError(f"{p}: not a folder")
    if (p / "yaml" / "front.yaml").is_file():
        return "neozhaoliang_svs"
    if (p / "data" / "front" / "camera_front_H.npy").is_file():
        return "dyfcalid_garage"
    if (p / "intrinsic" / "Front.json").is_file() and (p / "extrinsic" / "Front.json").is_file():
        return "pjlab_ocam_garage"
    if (p / "calibration.yaml").is_file() and "T_camera_from_ground" in (p / "calibration.yaml").read_text():
        return "pjlab_fisheye_road"
    looked = "; ".join(v[1] for v in LAYOUTS.values())
    raise CalibrationError(f"{p}: no known calibration layout (looked for: {looked})")


def import_rig(src_folder: str | os.PathLike, layout: str | None = None,
               refine_intrinsics: bool = True) -> ImportedRig:
    """Import the calibration in ``src_folder`` (layout auto-detected unless given).

    ``refine_intrinsics`` (homography layouts only): let fx, fy, cx, cy move with the pose so that
    the rig reproduces the source's ground mapping (docs/rig.md); False keeps the source's K as is.
    """
    src = Path(src_folder)
    kind = layout or detect_layout(src)
    if kind not in LAYOUTS:
        raise CalibrationError(f"{src}: unknown layout '{kind}' (known: {', '.join(LAYOUTS)})")
    if kind in ("neozhaoliang_svs", "dyfcalid_garage"):
        return LAYOUTS[kind][0](src, refine_intrinsics)
    return LAYOUTS[kind][0](src)

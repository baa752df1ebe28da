"""Importers of the real calibration layouts (real data: skipped when ../shared/realdata is absent)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from _geometry_realdata import realdata_set

from linemark.errors import CalibrationError
from linemark.geometry.camera import FisheyeCamera, OcamCamera
from linemark.geometry.importers import detect_layout, import_rig, native_bev
from linemark.geometry.rig import CAMERA_ORDER, Rig

pytestmark = pytest.mark.realdata
SETS = ["neozhaoliang_svs", "dyfcalid_garage", "pjlab_fisheye_road", "pjlab_ocam_garage"]


@pytest.mark.parametrize("name", SETS)
def test_import_each_layout(realdata, name, tmp_path):
    src = realdata_set(realdata, name)
    assert detect_layout(src) == name
    imp = import_rig(src)
    assert imp.kind == name
    rig = imp.rig
    expected_model = OcamCamera if name == "pjlab_ocam_garage" else FisheyeCamera
    for cam in rig:
        assert isinstance(cam.model, expected_model)
        c = cam.T_ego_cam[:3, 3]
        assert 0.3 < c[2] < 2.5, f"{cam.name}: camera height {c[2]:.2f} m"
        assert imp.images[cam.name].is_file()
    # cameras sit where their names say, looking outwards and down
    pos = {cam.name.value: cam.T_ego_cam[:3, 3] for cam in rig}
    assert pos["front"][0] > pos["rear"][0] + 2.0 and pos["left"][1] > pos["right"][1] + 1.0
    for cam in rig:
        assert cam.T_ego_cam[2, 2] < -0.1  # optical axis points down
    # rig.json round trip keeps the geometry and the source's BEV layout
    rig.save(tmp_path / "rig.json")
    again = Rig.load(tmp_path / "rig.json")
    assert native_bev(again) == imp.bev
    for a, b in zip(rig, again, strict=True):
        np.testing.assert_allclose(a.T_ego_cam, b.T_ego_cam)
        px = np.array([[100.0, 200.0], [300.0, 400.0]])
        np.testing.assert_allclose(a.model.unproject(px), b.model.unproject(px))


@pytest.mark.parametrize("name", ["neozhaoliang_svs", "dyfcalid_garage"])
def test_pose_reproduces_source_homography(realdata, name):
    imp = import_rig(realdata_set(realdata, name))
    assert set(imp.residual_px) == {c.value for c in CAMERA_ORDER}
    assert max(imp.residual_px.values()) < 3.0, imp.residual_px


def test_native_layouts(realdata):
    neo = import_rig(realdata_set(realdata, "neozhaoliang_svs"))
    assert (neo.bev.width_px, neo.bev.height_px, neo.bev.m_per_px) == (1200, 1600, 0.01)
    assert (neo.rig.footprint.length_m, neo.rig.footprint.width_m) == (5.0, 2.0)
    road = import_rig(realdata_set(realdata, "pjlab_fisheye_road"))
    assert road.bev.shape == (1000, 1000) and road.bev.m_per_px == pytest.approx(0.015)


# ------------------------------------------------------------------ bad input
def _copy(realdata, name, tmp_path):
    dst = tmp_path / name
    shutil.copytree(realdata_set(realdata, name), dst, ignore=shutil.ignore_patterns("*.png", "*.jpg", "LICENSE"))
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    dst.chmod(0o755)
    return dst


def test_missing_camera_file(realdata, tmp_path):
    d = _copy(realdata, "neozhaoliang_svs", tmp_path)
    (d / "yaml" / "left.yaml").unlink()
    with pytest.raises(CalibrationError, match=r"left\.yaml: file not found"):
        import_rig(d)


def test_wrong_matrix_shape(realdata, tmp_path):
    d = _copy(realdata, "neozhaoliang_svs", tmp_path)
    p = d / "yaml" / "rear.yaml" if (d / "yaml" / "rear.yaml").exists() else d / "yaml" / "back.yaml"
    text = p.read_text().replace("camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3",
                                 "camera_matrix: !!opencv-matrix\n   rows: 1\n   cols: 9")
    p.write_text(text)
    with pytest.raises(CalibrationError, match=r"back\.yaml: field 'camera_matrix' must have shape \(3, 3\)"):
        import_rig(d)


def test_nan_in_extrinsic(realdata, tmp_path):
    d = _copy(realdata, "pjlab_ocam_garage", tmp_path)
    p = d / "extrinsic" / "Right.json"
    j = json.loads(p.read_text())
    key = next(iter(j))
    j[key]["param"]["sensor_calib"]["data"][0][3] = float("nan")
    p.write_text(json.dumps(j))
    with pytest.raises(CalibrationError, match=r"Right\.json: field 'param\.sensor_calib' contains NaN"):
        import_rig(d)


def test_inf_in_yaml(realdata, tmp_path):
    d = _copy(realdata, "pjlab_fisheye_road", tmp_path)
    p = d / "calibration.yaml"
    p.write_text(p.read_text().replace("D: [-0.07031853,", "D: [.inf,", 1))
    with pytest.raises(CalibrationError, match=r"calibration\.yaml: field 'cameras\.Front\.D' contains NaN or inf"):
        import_rig(d)


def test_npy_wrong_shape(realdata, tmp_path):
    d = _copy(realdata, "dyfcalid_garage", tmp_path)
    np.save(d / "data" / "right" / "camera_right_K.npy", np.eye(4))
    with pytest.raises(CalibrationError, match=r"camera_right_K\.npy: field 'K' must have shape \(3, 3\)"):
        import_rig(d)


def test_unknown_folder(tmp_path):
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(CalibrationError, match="no known calibration layout"):
        detect_layout(tmp_path)
    with pytest.raises(CalibrationError, match="not a folder"):
        import_rig(tmp_path / "nope")

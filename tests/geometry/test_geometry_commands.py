"""CLI: ``linemark rig import|show`` and ``linemark stitch``, including the bad-input paths."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from _geometry_realdata import realdata_set
from test_stitch import RIG, rendered_frames

from linemark.cli import main
from linemark.geometry.rig import CAMERA_ORDER


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    RIG.save(d / "rig.json")
    paths = []
    for cam, img in zip(CAMERA_ORDER, rendered_frames(), strict=True):
        p = d / f"{cam.value}.png"
        cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        paths.append(str(p))
    return d, paths


def run_cli(argv, capsys):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_stitch_synthetic(synth, capsys, tmp_path):
    d, imgs = synth
    out = tmp_path / "bev.png"
    rc, so, _ = run_cli(["stitch", "--rig", d / "rig.json", *imgs, "--out", out], capsys)
    assert rc == 0 and "480x600" in so
    bev = cv2.imread(str(out))
    assert bev.shape == (600, 480, 3) and bev.mean() > 50
    rc, _, _ = run_cli(["stitch", "--rig", d / "rig.json", "--size", "240x300", "--m-per-px", "0.06", *imgs,
                        "--out", tmp_path / "small.png"], capsys)
    assert rc == 0 and cv2.imread(str(tmp_path / "small.png")).shape == (300, 240, 3)


def test_rig_show(synth, capsys):
    rc, so, _ = run_cli(["rig", "show", synth[0] / "rig.json"], capsys)
    assert rc == 0 and "front" in so and "opencv_fisheye" in so


@pytest.mark.parametrize("case,msg", [
    ("missing_image", "nope.png: file not found (left image)"),
    ("unreadable", "garbage.png: not a readable image (rear image)"),
    ("wrong_size", "camera 'front' of"),
    ("bad_size", "--size: expected WIDTHxHEIGHT"),
    ("bad_rig", "field 'T_ego_cam' contains NaN or inf"),
    ("no_rig", "file not found"),
    ("source_bev", "field 'source.bev' is missing"),
    ("rig_missing_camera", "missing camera(s) left"),
    ("rig_bad_shape", "field 'T_ego_cam' must be 4x4"),
    ("rig_bad_K", "field 'model.fx'"),
])
def test_stitch_bad_input(synth, capsys, tmp_path, case, msg):
    d, imgs = synth
    imgs = list(imgs)
    rig = d / "rig.json"
    extra = []
    if case == "missing_image":
        imgs[2] = tmp_path / "nope.png"
    elif case == "unreadable":
        (tmp_path / "garbage.png").write_bytes(b"not a png at all")
        imgs[1] = tmp_path / "garbage.png"
    elif case == "wrong_size":
        cv2.imwrite(str(tmp_path / "small.png"), np.zeros((10, 20, 3), np.uint8))
        imgs[0] = tmp_path / "small.png"
    elif case == "bad_size":
        extra = ["--size", "600"]
    elif case == "bad_rig":
        j = json.loads(rig.read_text())
        j["cameras"]["right"]["T_ego_cam"][0][3] = float("nan")
        rig = tmp_path / "bad_rig.json"
        rig.write_text(json.dumps(j))
    elif case.startswith("rig_"):
        j = json.loads(rig.read_text())
        if case == "rig_missing_camera":
            del j["cameras"]["left"]
        elif case == "rig_bad_shape":
            j["cameras"]["rear"]["T_ego_cam"] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
        else:
            del j["cameras"]["front"]["model"]["fx"]
        rig = tmp_path / "bad_rig.json"
        rig.write_text(json.dumps(j))
    elif case == "no_rig":
        rig = tmp_path / "missing.json"
    elif case == "source_bev":
        extra = ["--source-bev"]
    rc, _, err = run_cli(["stitch", "--rig", rig, *extra, *imgs, "--out", tmp_path / "o.png"], capsys)
    assert rc == 2
    assert err.startswith("error: ") and msg in err and err.count("\n") == 1, err
    assert not (tmp_path / "o.png").exists()


def test_stitch_missing_camera_argument(synth, capsys, tmp_path):
    d, imgs = synth
    with pytest.raises(SystemExit) as exc:
        main(["stitch", "--rig", str(d / "rig.json"), *imgs[:3], "--out", str(tmp_path / "o.png")])
    assert exc.value.code == 2
    assert "RIGHT" in capsys.readouterr().err


@pytest.mark.realdata
@pytest.mark.slow
def test_rig_import_and_stitch_real(realdata, capsys, tmp_path):
    src = realdata_set(realdata, "neozhaoliang_svs")
    rc, so, _ = run_cli(["rig", "import", src, "--out", tmp_path / "rig.json"], capsys)
    assert rc == 0 and "neozhaoliang_svs" in so
    imgs = [src / "images" / f"{n}.png" for n in ("front", "back", "left", "right")]
    rc, so, _ = run_cli(["stitch", "--rig", tmp_path / "rig.json", "--source-bev", *imgs, "--out",
                         tmp_path / "bev.png"], capsys)
    assert rc == 0 and "1200x1600" in so
    assert cv2.imread(str(tmp_path / "bev.png")).shape == (1600, 1200, 3)


def test_rig_import_unknown_folder(capsys, tmp_path):
    rc, _, err = run_cli(["rig", "import", tmp_path, "--out", tmp_path / "r.json"], capsys)
    assert rc == 2 and "no known calibration layout" in err

"""generate_sequence / linemark generate: the network-size output, determinism, presets, bad input."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from linemark.cli import main
from linemark.data.labels import painted_lines
from linemark.data.presets import PRESETS, get_preset
from linemark.data.scene import SyntheticScene
from linemark.data.sequence import Sequence
from linemark.data.synth import generate_sequence
from linemark.errors import ConfigError, SequenceError
from linemark.geometry.bev import BevSpec
from linemark.geometry.rig import CAMERA_ORDER
from linemark.landmarks import LandmarkType, MaskClass


def _digest(root):
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_network_size_sequence(small_sequence):
    seq = Sequence.open(small_sequence)
    assert len(seq) == 8 and seq.report == [] and seq.has_ground_truth
    assert seq.image_size == (256, 192) and seq.bev_spec == BevSpec().scaled_to(240, 192)
    assert seq.meta["preset"] == "default" and seq.meta["seed"] == 5
    f = seq[4]
    assert all(im.shape == (192, 256, 3) and im.dtype == np.uint8 for im in f.images.values())
    assert f.gt.bev_mask.shape == (240, 192) and set(np.unique(f.gt.bev_mask)) <= {0, 1, 2, 3}
    assert (f.gt.bev_mask == MaskClass.PARKING).any()
    types = {ln.type for ln in f.gt.lines}
    assert LandmarkType.PARKING in types and (LandmarkType.LANE in types or LandmarkType.MEDIAN in types)
    b = f.gt.vehicles_2d
    assert len(b) > 0 and (b.boxes_xyxy[:, :2] >= -0.5).all()
    assert (b.boxes_xyxy[:, 2] <= 255.5).all() and (b.boxes_xyxy[:, 3] <= 191.5).all()
    assert ((f.gt.occlusion >= 0) & (f.gt.occlusion <= 1)).all()
    dt = np.diff(seq.timestamps_s)
    np.testing.assert_allclose(dt, 0.1, atol=1e-9)
    steps = np.linalg.norm(np.diff(seq.poses[:, :2, 3], axis=0), axis=1)
    assert (steps < 0.6).all()  # smooth, <= 6 m/s


@pytest.mark.slow
def test_same_seed_same_bytes_whatever_the_workers(tmp_path):
    a = generate_sequence(tmp_path / "a", 4, 3, "worn", (160, 120), BevSpec().scaled_to(120, 96), progress=False, workers=1)
    b = generate_sequence(tmp_path / "b", 4, 3, "worn", (160, 120), BevSpec().scaled_to(120, 96), progress=False, workers=2)
    da, db = _digest(a), _digest(b)
    da.pop("sequence.json"), db.pop("sequence.json")  # holds the folder name
    assert da == db
    c = generate_sequence(tmp_path / "c", 4, 4, "worn", (160, 120), BevSpec().scaled_to(120, 96), progress=False)
    assert _digest(c)["images/front/000002.jpg"] != da["images/front/000002.jpg"]


@pytest.mark.slow
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_renders(preset):
    sc = SyntheticScene(get_preset(preset), 1, 30, (160, 120), BevSpec().scaled_to(120, 96))
    f = sc.render(20)
    assert set(f.images) == set(CAMERA_ORDER)
    means = [im.mean() for im in f.images.values()]
    assert all(10 < m < 200 for m in means), means
    assert f.gt.bev_mask.shape == (120, 96)


def test_presets_differ_as_documented():
    night, day = get_preset("night"), get_preset("default")
    assert night.lighting == "night" and night.noise_sigma > day.noise_sigma
    assert get_preset("occluded").occupancy > day.occupancy and get_preset("occluded").num_moving > day.num_moving
    assert get_preset("perpendicular").route == "perpendicular" and get_preset("worn").wear > day.wear


def test_perpendicular_route_crosses_lines_at_right_angles():
    sc = SyntheticScene(get_preset("perpendicular"), 0, 200, (160, 120), BevSpec())
    angles = []
    for i in range(0, 200, 10):
        T = sc.trajectory.T_world_ego(i)
        for ln in painted_lines(sc.paint, T, sc.bev_spec):
            if ln.role != "divider" and ln.type in (LandmarkType.LANE, LandmarkType.MEDIAN):
                d = ln.points_m[-1] - ln.points_m[0]
                angles.append(abs(np.degrees(np.arctan2(d[1], d[0]))) % 180)
    angles = np.array(angles)
    assert ((angles > 80) & (angles < 100)).sum() >= 5  # lane/median lines seen across the ego heading


def _yaw_span_deg(preset: str, seed: int, frames: int = 50) -> float:
    sc = SyntheticScene(get_preset(preset), seed, frames, (160, 120), BevSpec())
    yaw = np.unwrap(sc.trajectory.poses_se2[:, 2])
    return float(np.degrees(yaw.max() - yaw.min()))


def test_turns_route_makes_short_clips_turn():
    # the training data's 50-frame clips: 'aisles' starts from rest mid-aisle and drives straight; 'turns' is
    # the same drive entered at speed before the aisle's end, so its clips turn into the next aisle
    turns = get_preset("turns")
    assert turns.route == "turns" and turns.stop_probability == 0.0
    yt = get_preset("yellow_turns")
    assert yt.route == "turns" and yt.yellow_parking == get_preset("yellow").yellow_parking
    for seed in range(3):
        assert _yaw_span_deg("default", seed) < 10.0
        assert _yaw_span_deg("turns", seed) > 40.0
    sc = SyntheticScene(turns, 0, 5, (160, 120), BevSpec())
    assert sc.trajectory.speed_mps[0] > 1.0          # entered at speed, not from rest


def test_end_aisle_route_drives_along_the_turning_aisle():
    # 'end_aisle' joins the turns drive at the end of its turn: a 50-frame clip runs along the turning aisle
    # (x near the lot's end), across the direction of the aisles, and starts at speed
    from linemark.data.layout import END_AISLE_M
    for name in ("end_aisle", "yellow_end_aisle"):
        cfg = get_preset(name)
        assert cfg.route == "end_aisle" and cfg.stop_probability == 0.0
    assert get_preset("yellow_end_aisle").yellow_parking == get_preset("yellow").yellow_parking
    for seed in range(3):
        sc = SyntheticScene(get_preset("end_aisle"), seed, 50, (160, 120), BevSpec())
        x, yaw = sc.trajectory.poses_se2[:, 0], sc.trajectory.poses_se2[:, 2]
        x_end = sc.world.size_m[0] - END_AISLE_M / 2
        assert np.mean(np.abs(x - x_end) < 1.5) > 0.8
        across = np.abs(np.cos(yaw)) < np.cos(np.deg2rad(60.0))     # heading within 30 deg of +-y
        assert across.mean() > 0.6
        assert sc.trajectory.speed_mps[0] > 0.2


def test_unknown_route_is_named():
    with pytest.raises(ConfigError, match="field 'route' is 'spiral'"):
        get_preset("default", route="spiral")


def test_bad_input_is_refused_and_nothing_is_overwritten(tmp_path):
    with pytest.raises(ConfigError, match="field 'preset' is 'foggy'"):
        generate_sequence(tmp_path / "x", 3, 0, "foggy", (160, 120), progress=False)
    with pytest.raises(ConfigError, match="field 'frames' must be a positive integer, got -2"):
        generate_sequence(tmp_path / "x", -2, 0, "default", (160, 120), progress=False)
    with pytest.raises(ConfigError, match="field 'image_size'"):
        generate_sequence(tmp_path / "x", 3, 0, "default", (2000, 1500), progress=False)
    assert not (tmp_path / "x").exists()
    a = generate_sequence(tmp_path / "a", 3, 0, "default", (160, 120), progress=False)
    before = _digest(a)
    with pytest.raises(SequenceError, match="already holds a different sequence"):
        generate_sequence(a, 3, 1, "default", (160, 120), progress=False)
    assert _digest(a) == before
    generate_sequence(a, 3, 0, "default", (160, 120), progress=False)  # the same sequence: fine
    assert _digest(a) == before
    generate_sequence(a, 2, 1, "default", (160, 120), progress=False, force=True)
    assert Sequence.open(a).meta["seed"] == 1 and len(Sequence.open(a)) == 2


def test_cli_generate_and_errors(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["generate", str(out), "--frames", "3", "--seed", "2", "--size", "160x120", "--bev", "120x96",
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "wrote 3 frames" in text and "frames/s" in text
    assert json.loads((out / "sequence.json").read_text())["meta"]["image_size"] == [160, 120]
    assert main(["generate", str(out), "--frames", "3", "--seed", "9", "--size", "160x120", "--quiet"]) == 2
    assert "error:" in capsys.readouterr().err
    assert main(["generate", str(tmp_path / "n"), "--frames", "-1", "--quiet"]) == 2
    assert "field 'frames'" in capsys.readouterr().err
    assert main(["generate", str(tmp_path / "n"), "--preset", "nope", "--quiet"]) == 2
    assert main(["generate", str(tmp_path / "n"), "--size", "big", "--quiet"]) == 2
    assert "--size: expected WIDTHxHEIGHT" in capsys.readouterr().err
    assert not (tmp_path / "n").exists()

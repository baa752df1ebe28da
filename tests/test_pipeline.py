"""The Pipeline (linemark/pipeline.py) and its result (linemark/results.py) on the toy sequence."""

import json

import numpy as np
import pytest
from _linemark_toy import write_toy_sequence

from linemark.data.sequence import Sequence
from linemark.errors import LineMarkError, SequenceError
from linemark.fitting import FittingConfig
from linemark.fitting.fit import on_grid
from linemark.fitting.lines import FittedLine
from linemark.landmarks import LandmarkType
from linemark.pipeline import (
    FrameResult,
    GtPerception,
    NoisyGtPerception,
    Pipeline,
    PipelineConfig,
    make_perception,
    run_sequence,
)
from linemark.results import STAGES, read_result, write_result


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return Sequence.open(write_toy_sequence(tmp_path_factory.mktemp("toy") / "toy"))


def test_process_gives_typed_result_with_all_stages(toy):
    pipe = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(), GtPerception())
    res = pipe.process(toy[0])
    assert isinstance(res, FrameResult)
    assert res.bev.shape == (*toy.bev_spec.shape, 3) and res.bev.dtype == np.uint8
    assert set(res.stage_ms) == set(STAGES)
    assert res.masks.labels.shape == toy.bev_spec.shape
    types = sorted(set(res.raw_lines.type.tolist()))
    assert types == [1, 2, 3, 4]
    assert len(res.filtered_lines) == len(res.raw_lines)          # first frame: published at once
    assert np.all(res.filtered_lines.track_id > 0)
    assert res.stage_ms["stitch"] > 0


def test_skipped_stitch_reports_no_time(toy):
    res = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(stitch=False), GtPerception()).process(toy[0])
    assert res.bev is None
    assert res.stage_ms["stitch"] == 0.0


def test_stateful_and_reset(toy):
    pipe = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(stitch=False), GtPerception())
    results = list(run_sequence(pipe, toy, progress=False))
    assert len(results) == len(toy)
    painted = [r.filtered_lines[r.filtered_lines.type != int(LandmarkType.VEHICLE_BOUNDARY)] for r in results]
    ids = [set(p.track_id.tolist()) for p in painted]
    assert all(s == ids[0] for s in ids) and len(ids[0]) == 4      # painted-line tracks persist over time
    lanes = results[-1].filtered_lines.of_type(LandmarkType.LANE)
    assert sorted(np.round(np.abs(lanes.lateral_m), 1).tolist()) == pytest.approx([1.8, 1.8], abs=0.35)
    pipe.reset()
    assert pipe.tracker.tracks == []


def test_no_filter_publishes_raw(toy):
    pipe = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(filtering=False, stitch=False), GtPerception())
    res = pipe.process(toy[3])
    assert res.filtered_lines is res.raw_lines and np.all(np.isnan(res.raw_lines.sigma))


def test_json_roundtrip(toy, tmp_path):
    pipe = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(stitch=False), NoisyGtPerception(seed=3))
    res = pipe.process(toy[1])
    p = write_result(tmp_path, res)
    d = read_result(p)
    assert d["index"] == 1 and set(d["stage_ms"]) == set(STAGES)
    assert np.allclose(d["raw_lines"].lateral_m, res.raw_lines.lateral_m, atol=1e-4)
    assert d["filtered_lines"].track_id.tolist() == res.filtered_lines.track_id.tolist()
    json.dumps(res.to_json(), allow_nan=False)                      # strict JSON: no NaN tokens
    assert np.allclose(np.asarray(res.to_json()["parked_cars_m"]).reshape(-1, 2), res.cars_m, atol=1e-4)
    assert np.allclose(np.asarray(res.to_json()["parked_car_keypoints_m"]).reshape(-1, 2), res.keypoints_m, atol=1e-4)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "x"}')
    with pytest.raises(LineMarkError, match="bad.json"):
        read_result(bad)


def test_noisy_perception_is_seeded(toy):
    f = toy[2]
    a = NoisyGtPerception(seed=5)(f, None, toy.bev_spec)[0].labels
    b = NoisyGtPerception(seed=5)(f, None, toy.bev_spec)[0].labels
    c = NoisyGtPerception(seed=6)(f, None, toy.bev_spec)[0].labels
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_missing_pose_and_time_gap_do_not_crash(tmp_path):
    seq = Sequence.open(write_toy_sequence(tmp_path / "holes", frames=12, missing_pose=(4, 5), time_gap_at=8))
    pipe = Pipeline(seq.rig, seq.bev_spec, PipelineConfig(stitch=False), GtPerception())
    results = list(run_sequence(pipe, seq, progress=False))
    ev = [e for r in results for e in r.events]
    assert any("no odometry" in e for e in ev) and any("reset" in e for e in ev)
    assert all(len(r.filtered_lines) >= 4 for r in results)


def test_gt_perception_without_gt_says_so(tmp_path):
    seq = Sequence.open(write_toy_sequence(tmp_path / "nogt", frames=2, has_gt=False))
    pipe = Pipeline(seq.rig, seq.bev_spec, PipelineConfig(), GtPerception())
    with pytest.raises(SequenceError, match="no ground truth"):
        pipe.process(seq[0])


def test_make_perception_unknown():
    with pytest.raises(LineMarkError, match="perception"):
        make_perception("oracle")


def test_fit_stage_refines_noisy_cars_by_the_bev_contact_shadow(toy):
    from linemark.fitting import FittingConfig

    frame = toy[0]
    std = (0.56, 0.56, 0.30, 0.30)
    masks, vehicles, _ = GtPerception()(frame, None, toy.bev_spec)
    spec, m = toy.bev_spec, toy.bev_spec.m_per_px
    plain = Pipeline(toy.rig, spec, PipelineConfig(fitting=FittingConfig(keypoint_std_m=std)), GtPerception())
    fs = plain.fit_stage(masks, vehicles, None)
    cars = fs.cars_m
    assert np.array_equal(fs.keypoints_m, cars)                     # nothing refined without a BEV
    half = toy.rig.footprint.width_m / 2
    beside = np.abs(cars[:, 1]) > half
    assert beside.any()
    # a floor whose shadow starts 0.2 m beyond every car beside the ego (columns: u = ego_u - y / m)
    lum = np.full(spec.shape, 120.0)
    cols = np.arange(spec.width_px)
    for y in cars[beside, 1]:
        edge = y + 0.2 * np.sign(y)
        lum[:, (cols < spec.ego_u - edge / m) if y > 0 else (cols > spec.ego_u - edge / m)] = 50.0
    bev = np.repeat(lum[..., None], 3, axis=2).astype(np.uint8)
    on = FittingConfig(keypoint_std_m=std, contact_ratio=0.8)
    pipe = Pipeline(toy.rig, spec, PipelineConfig(fitting=on), GtPerception())
    fs2 = pipe.fit_stage(masks, vehicles, None, bev)
    cars2, var2, raw2 = fs2.cars_m, fs2.cars_var_m2, fs2.raw
    assert np.array_equal(fs2.keypoints_m, cars)                    # the key points they came from
    moved = np.abs(cars2[:, 1] - cars[:, 1])
    refined = moved > 0
    assert refined.any() and not refined[~beside].any()
    assert moved[refined] == pytest.approx(0.2, abs=1.5 * m)          # where the shadow is, not the key point
    assert np.all(var2[refined] <= on.contact_std_m ** 2 + 1e-12)
    assert np.array_equal(cars2[:, 0], cars[:, 0])
    # the raw boundary lines are drawn through the refined cars
    vb = int(LandmarkType.VEHICLE_BOUNDARY)
    assert raw2.lateral_m[raw2.type == vb] == pytest.approx(pipe.boundary_rule(cars2, var2).lateral_m)
    # without a BEV, or with exact key points (no noise model: ground truth), nothing moves
    assert np.array_equal(pipe.fit_stage(masks, vehicles, None).cars_m, cars)
    exact = Pipeline(toy.rig, spec, PipelineConfig(fitting=FittingConfig(contact_ratio=0.8)), GtPerception())
    assert np.array_equal(exact.fit_stage(masks, vehicles, None, bev).cars_m, exact.fit_stage(masks, vehicles, None).cars_m)
    # boxes whose key points the refiner placed (a finite spread): their cars are left as they are, unless the
    # config asks for the step on them too (contact_refined)
    from linemark.structures import VehicleBoxes

    spread = VehicleBoxes(vehicles.boxes_xyxy, vehicles.scores, vehicles.camera, vehicles.track_id, vehicles.parked,
                          vehicles.contact_uv, np.full(len(vehicles), 3.0))
    assert np.array_equal(pipe.fit_stage(masks, spread, None, bev).cars_m, plain.fit_stage(masks, spread, None).cars_m)
    both = Pipeline(toy.rig, spec, PipelineConfig(fitting=FittingConfig(keypoint_std_m=std, contact_ratio=0.8,
                                                                        contact_refined=True)), GtPerception())
    assert np.array_equal(both.fit_stage(masks, spread, None, bev).cars_m, cars2)


def _median_lines(headings_deg, lengths_m):
    from linemark.structures import LineDetections
    h = np.deg2rad(np.asarray(headings_deg, float))
    half = np.asarray(lengths_m, float)[:, None] / 2 * np.stack([np.cos(h), np.sin(h)], 1)
    n = len(h)
    return LineDetections.from_arrays(np.full(n, int(LandmarkType.MEDIAN), np.int8), np.zeros(n), np.zeros(n),
                                      np.zeros(n), h, np.zeros((n, 2)), np.stack([-half, half], 1))


def test_the_aisle_prior_is_a_world_frame_running_mean(toy):
    from linemark.geometry.transforms import se2_to_T
    pipe = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(stitch=False), GtPerception())
    T0 = se2_to_T(0.0, 0.0, 0.0)
    assert pipe._aisle_prior(T0) is None
    pipe._remember_aisle(_median_lines([0.0], [5.0]), T0)
    assert pipe._aisle_prior(T0) == pytest.approx(0.0)
    # the ego turns by 90 deg: the aisle lies across it now, carried by odometry
    assert pipe._aisle_prior(se2_to_T(1.0, 2.0, np.pi / 2)) == pytest.approx(-np.pi / 2)
    # one frame whose only line is a false one 60 deg off moves the prior by a few degrees, not onto it (nearer the
    # angle across the prior than the prior, it counts as 90 deg from its own angle: -30 deg)
    pipe._remember_aisle(_median_lines([60.0], [5.0]), T0, pipe._aisle_prior(T0))
    assert -np.deg2rad(10.0) < pipe._aisle_prior(T0) < 0.0
    # with both in view, the cluster nearest the prior is the frame's aisle angle
    prior = pipe._aisle_prior(T0)
    pipe._remember_aisle(_median_lines([2.0, 60.0, 61.0], [2.0, 5.0, 4.0]), T0, prior)
    assert abs(pipe._aisle_prior(T0)) < np.deg2rad(10.0)
    # memory 0: the last frame's angle alone
    last = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(fitting=FittingConfig(aisle_prior_memory=0.0), stitch=False),
                    GtPerception())
    last._remember_aisle(_median_lines([0.0], [5.0]), T0)
    last._remember_aisle(_median_lines([60.0], [5.0]), T0, 0.0)
    assert last._aisle_prior(T0) == pytest.approx(np.deg2rad(60.0))
    pipe.reset()
    assert pipe._aisle_prior(T0) is None


def test_lines_across_the_aisle_prior_confirm_it(toy):
    """Frames whose only lane / median lines run across the aisle (a cross aisle's; the turning aisle's at the
    lot's end) leave the prior on the aisle: averaged as doubled angles, they would cancel it to an angle of
    neither, off which the grid check then drops every true line, and no frame could correct it again."""
    from linemark.geometry.transforms import se2_to_T
    pipe = Pipeline(toy.rig, toy.bev_spec, PipelineConfig(stitch=False), GtPerception())
    T0 = se2_to_T(0.0, 0.0, 0.0)
    pipe._remember_aisle(_median_lines([2.0], [5.0]), T0)
    for _ in range(5):
        pipe._remember_aisle(_median_lines([-88.0], [5.0]), T0, pipe._aisle_prior(T0))
    assert pipe._aisle_prior(T0) == pytest.approx(np.deg2rad(2.0))      # (-88 deg counts as +2)
    assert abs(pipe._aisle_world_z) > 0.99
    # the grid check keeps a line across the prior, and drops one 40 deg off it
    assert on_grid(_fitted_at(-88.0), pipe._aisle_prior(T0), 15.0)
    assert not on_grid(_fitted_at(40.0), pipe._aisle_prior(T0), 15.0)


def _fitted_at(heading_deg: float) -> FittedLine:
    """A fitted lane line of ego heading ``heading_deg`` (BEV direction (-sin h, -cos h))."""
    h = np.deg2rad(heading_deg)
    return FittedLine(LandmarkType.LANE, np.array([50.0, 50.0]), np.array([-np.sin(h), -np.cos(h)]), -20.0, 20.0)

"""Pure parts of the studio: board layout mapping, pointer hit tests, timeline jumps, pre-annotation,
worker caching/invalidation, fisheye projection — no browser."""
from __future__ import annotations

import numpy as np
import pytest

from annotations import load_schema
from linemark.geometry.rig import CAMERA_ORDER
from linemark_studio import labels as L
from linemark_studio.annotate import box_hit, drag_box, nearest_line, nearest_vertex
from linemark_studio.layout import BoardLayout, project_to_screen, ray_hit_z0, top_down_camera
from linemark_studio.timeline import frame_scores, next_flagged_frame, worst_frame


def test_board_pixel_world_roundtrip_and_screen_projection():
    lay = BoardLayout.make((480, 600), (320, 240))
    uv = np.array([[0.0, 0.0], [479.0, 599.0], [123.4, 456.7]])
    w = lay.bev.pixel_to_world(uv)
    assert np.allclose(lay.bev.world_to_pixel(w), uv)
    assert w[0, 1] > w[1, 1] and w[0, 0] < w[1, 0]  # row 0 at the top, column 0 at the left
    front, rear = lay.fisheye[CAMERA_ORDER[0]], lay.fisheye[CAMERA_ORDER[1]]
    assert front.cy > lay.bev.cy > rear.cy
    pos, look, up = top_down_camera(lay.bounds(), fov_rad=1.3, aspect=1.0)
    x, y = project_to_screen(look, pos, look, up, 1.3, 1.0)
    assert (x, y) == pytest.approx((0.5, 0.5))
    x0, x1, y0, y1 = lay.bounds()
    for corner in ([x0, y1, 0], [x1, y0, 0]):
        sx, sy = project_to_screen(corner, pos, look, up, 1.3, 1.0)
        assert 0 <= sx <= 1 and 0 <= sy <= 1
    sx, sy = project_to_screen([x0, y1, 0], pos, look, up, 1.3, 1.0)
    assert sx < 0.5 and sy < 0.5  # top-left of the board at the top-left of the screen
    hit = ray_hit_z0(pos, np.array(w[2]) - pos)
    assert np.allclose(hit[:2], w[2, :2])


def test_hit_tests_and_box_drag():
    lab, lid = L.add_line(L.FrameLabels(frame=0), 1, [(10, 10), (100, 10)], 0.15)
    lab, bid = L.add_box(lab, "front", (50, 50, 150, 120))
    assert nearest_vertex(lab.lines, (12, 13)) == (lid, 0)
    assert nearest_vertex(lab.lines, (50, 40)) is None
    assert nearest_line(lab.lines, (55, 14)) == lid
    assert box_hit(lab.boxes, "front", (100, 80)) == (bid, "inside")
    assert box_hit(lab.boxes, "front", (149, 119)) == (bid, "x1y1")
    assert box_hit(lab.boxes, "rear", (100, 80)) is None
    assert drag_box((50, 50, 150, 120), "inside", (100, 80), (110, 70)) == (60, 40, 160, 110)
    assert drag_box((50, 50, 150, 120), "x0y0", (50, 50), (200, 60)) == (150, 60, 200, 120)


def test_timeline_jumps():
    s = frame_scores("sigma", np.array([np.nan, 1.0, 5.0, 2.0]), np.zeros(4), np.zeros(4))
    assert worst_frame(s) == 2
    assert next_flagged_frame(s, 2, 1.5) == 3 and next_flagged_frame(s, 3, 1.5) == 2
    assert worst_frame(np.full(3, np.nan)) is None
    with pytest.raises(ValueError):
        frame_scores("bogus", s, s, s)


def test_shown_rate_over_the_last_seconds():
    from linemark_studio.timeline import shown_rate

    ticks = [10.0 + k * 0.125 for k in range(40)]           # 8 frames/s, the last at 14.875 s
    assert shown_rate(ticks, 14.9) == pytest.approx(8.0)
    assert shown_rate(ticks + [20.0], 20.1) is None          # one frame in the window: too few
    slow = [0.0, 0.5, 1.0, 1.5]                               # 2 frames/s
    assert shown_rate(slow, 1.6) == pytest.approx(2.0)
    assert shown_rate([], 5.0) is None


def test_worker_caches_and_reruns_on_param_change(tiny_sequence):
    from dataclasses import replace

    from linemark_studio.runner import StudioParams, make_runner
    from linemark_studio.source import SequenceSource
    from linemark_studio.worker import PipelineWorker

    src = SequenceSource.open(tiny_sequence)
    w = PipelineWorker(src, {"A": StudioParams(perception="gt"), "B": StudioParams(filtering=False, perception="gt")},
                       make_runner)
    w.prefetch = False
    w.start()
    try:
        w.want("t", 5, "A")
        r5 = w.wait_for("A", 5, timeout=60)
        assert r5 is not None and w.progress("A") == 6 and w.progress("B") == 0  # only what was asked
        assert w.result("A", 3) is w.result("A", 3)  # cached
        old = w.result("A", 2)
        w.set_params("A", replace(w.params("A"), sigma_threshold=3.0))
        assert w.progress("A") == 0 and w.result("A", 2) is None
        assert w.wait_for("A", 5, timeout=60) is not None and w.result("A", 2) is not old
        assert (w.result("A", 5).filtered_lines.track_id >= 0).any()
        w.want("t", 4, "B")
        rb = w.wait_for("B", 4, timeout=60)
        assert (rb.filtered_lines.track_id < 0).all() and np.isfinite(rb.filtered_lines.sigma).any()
    finally:
        w.stop()


def test_preannotate_from_result(tiny_sequence):
    from linemark_studio.preannotate import labels_from_result
    from linemark_studio.runner import PipelineRunner, StudioParams
    from linemark_studio.source import SequenceSource

    src = SequenceSource.open(tiny_sequence)
    run = PipelineRunner(src, StudioParams(filtering=False, perception="gt"))
    res = run.process(src.frame(0))
    lab = labels_from_result(L.FrameLabels(frame=0), res, src, load_schema())
    assert len(lab.lines) == int(res.filtered_lines.accepted.sum()) >= 2
    mask = L.rasterise_mask(lab, src.bev_spec, load_schema())
    gt = src.frame(0).gt.bev_mask
    both = (mask > 0) & (gt > 0)
    assert both.sum() > 0.5 * (gt == 2).sum()  # the pre-annotated lane lines cover the GT lane paint
    copied = L.copy_content(L.FrameLabels(frame=1, review="accepted"), lab)
    assert [x.points_px for x in copied.lines] == [x.points_px for x in lab.lines] and copied.review == "accepted"


def test_stage_times_report_the_sources_stitch(tiny_sequence):
    """The studio stitches each frame once, in the source; the profiler shows that time as the stitch
    stage (the pipeline itself is configured not to stitch and only times the skipped step)."""
    from linemark_studio.runner import PipelineRunner, StudioParams
    from linemark_studio.source import SequenceSource

    src = SequenceSource.open(tiny_sequence)
    fd = src.frame(1)
    assert fd.stitch_ms > 0.05
    res = PipelineRunner(src, StudioParams(perception="gt")).process(fd)
    assert res.stage_ms["stitch"] == pytest.approx(fd.stitch_ms)
    assert res.stage_ms["decode"] == pytest.approx(fd.decode_ms)


def test_detected_cars_are_placed_beside_their_key_point_away_from_the_ego():
    from linemark_studio.scene3d import DETECTED_CAR_SIZE_M, detected_car_boxes

    L_, W, H = DETECTED_CAR_SIZE_M
    boxes = detected_car_boxes(np.array([[2.0, 3.0], [-1.0, -2.5], [np.nan, 1.0]]))
    assert len(boxes) == 2  # the non-finite key point is left out
    (c0, s0), (c1, s1) = boxes
    assert c0 == pytest.approx((2.0, 3.0 + W / 2, H / 2)) and s0 == (L_, W, H)
    assert c1 == pytest.approx((-1.0, -2.5 - W / 2, H / 2))
    assert detected_car_boxes(None) == []


def test_fisheye_projection_of_ground_line(tiny_sequence):
    from linemark_studio.source import SequenceSource
    from linemark_studio.views_fisheye import project_polylines

    src = SequenceSource.open(tiny_sequence)
    cam = src.rig["front"]
    pieces = project_polylines(cam, [np.array([[3.0, 2.2], [8.0, 2.2]]), np.array([[-8.0, 0.0], [-5.0, 0.0]])], 1.0)
    assert pieces[0] and not pieces[1]  # in front: seen; behind the car: not seen by the front camera
    p = pieces[0][0]
    w, h = cam.image_size
    assert (p[:, 0] >= -w).all() and (p[:, 1] < 2 * h).all()


def test_boxes_show_their_key_point_and_the_refiners_spread():
    from linemark.structures import VehicleBoxes
    from linemark_studio.views_fisheye import draw_boxes

    boxes = VehicleBoxes(np.array([[10, 10, 90, 70], [110, 10, 190, 70], [10, 110, 90, 170]], np.float32),
                         np.array([0.9, 0.9, 0.9]), np.zeros(3, np.int8),
                         contact_uv=np.array([[50.0, 60.0], [150.0, 60.0], [np.nan, np.nan]]),
                         contact_spread_px=np.array([np.nan, 12.0, 5.0]))
    img = np.zeros((200, 200, 3), np.uint8)
    draw_boxes(img, boxes, 1.0, (255, 0, 0), 1, label=False)
    red = img[:, :, 0] > 0
    assert red[60, 50] and red[60, 150]                     # the key points' crosses
    assert red[60, 162] or red[60, 161] or red[60, 163]     # the circle of 12 px around the second
    assert not red[60, 36:46].any()                         # no spread: no circle around the first
    assert not red[140, 30:70].any()                        # no key point: nothing inside the third box


def test_perception_auto_switches_to_the_net_when_the_model_exists(monkeypatch, tmp_path):
    from linemark.net import runtime
    from linemark_studio import runner

    monkeypatch.setattr(runtime, "resolve_model_path", lambda p: tmp_path / "small.onnx")
    assert runner.resolve_perception("auto") == "gt"
    (tmp_path / "small.onnx").write_bytes(b"onnx")
    assert runner.resolve_perception("auto") == "net"
    assert runner.resolve_perception("gt") == "gt"


def _same(a, b) -> bool:
    import dataclasses

    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name), equal_nan=getattr(a, f.name).dtype.kind == "f")
               for f in dataclasses.fields(a))


def test_worker_results_equal_the_plain_pipeline(tiny_sequence):
    """The studio stitches once (source), prepares the perception ahead in another thread and shares
    the ONNX session: the results must still be those of ``Pipeline.process`` frame by frame."""
    from dataclasses import replace

    from linemark.pipeline import Pipeline, make_perception
    from linemark_studio.runner import StudioParams, _net_available, make_pipeline_config, make_runner
    from linemark_studio.source import SequenceSource
    from linemark_studio.worker import PipelineWorker

    perception = "net" if _net_available() else "gt-noisy"
    src = SequenceSource.open(tiny_sequence)
    n = len(src)
    params = StudioParams(perception=perception, sigma_threshold=4.0)
    w = PipelineWorker(src, {"A": params}, make_runner)
    w.start()
    try:
        w.want("t", n - 1)
        assert w.wait_for("A", n - 1, timeout=300) is not None
        got = w.results("A")
    finally:
        w.stop()
    assert w.prepare_cpu_s > 0  # frames were prepared ahead in the prepare thread
    import linemark.pipeline as mod

    cfg = replace(make_pipeline_config(mod, params), stitch=True)
    pipe = Pipeline(src.rig, src.bev_spec, cfg, make_perception(perception, score_threshold=params.score_threshold))
    for i in range(n):
        ref = pipe.process(src.seq[i])
        r = got[i]
        assert r.error is None and r.perception == perception
        assert np.array_equal(r.mask_labels, ref.masks.labels), i
        assert _same(r.vehicles, ref.vehicles), i
        assert _same(r.raw_lines, ref.raw_lines) and _same(r.filtered_lines, ref.filtered_lines), i
        assert np.array_equal(src.view(i).bev, ref.bev)  # the one stitched BEV is the pipeline's
        assert np.array_equal(r.cars_m, ref.cars_m), i   # the parked cars the boundary line runs through


def test_two_runs_share_each_frames_perception_and_fit_and_still_equal_their_pipelines(tiny_sequence, monkeypatch):
    """Runs A (filtering on) and B (off) with one perception: each frame is perceived once and fitted
    once (before, each run perceived and fitted every frame itself), and each run's results are still
    those of its own plain ``Pipeline``."""
    from dataclasses import replace

    import linemark.fitting.fit as fit_mod
    import linemark.pipeline as mod
    from linemark.pipeline import NoisyGtPerception, Pipeline, make_perception
    from linemark_studio.runner import StudioParams, make_pipeline_config, make_runner
    from linemark_studio.source import SequenceSource
    from linemark_studio.worker import PipelineWorker

    perceived, fitted = [], []
    perceive = NoisyGtPerception.__call__
    monkeypatch.setattr(NoisyGtPerception, "__call__", lambda self, f, *a: perceived.append(f.index) or perceive(self, f, *a))
    fit = mod.fit_frame
    monkeypatch.setattr(mod, "fit_frame", lambda *a, **k: fitted.append(1) or fit(*a, **k))
    src = SequenceSource.open(tiny_sequence)
    n = len(src)
    runs = {"A": StudioParams(perception="gt-noisy"), "B": StudioParams(perception="gt-noisy", filtering=False)}
    w = PipelineWorker(src, runs, make_runner)
    w.start()
    try:
        w.want("t", n - 1)
        assert w.wait_for("A", n - 1, timeout=300) is not None and w.wait_for("B", n - 1, timeout=300) is not None
    finally:
        w.stop()
    assert sorted(perceived) == list(range(n)), perceived   # once per frame, not once per run
    assert len(fitted) == n
    assert fit_mod is not None
    for name, params in runs.items():
        cfg = replace(make_pipeline_config(mod, params), stitch=True)
        pipe = Pipeline(src.rig, src.bev_spec, cfg, make_perception("gt-noisy", score_threshold=params.score_threshold))
        got = w.results(name)
        for i in range(n):
            ref = pipe.process(src.seq[i])
            assert _same(got[i].raw_lines, ref.raw_lines), (name, i)
            if params.filtering:
                assert _same(got[i].filtered_lines, ref.filtered_lines), (name, i)
            else:   # the raw fits, with the shadow tracker's sigma
                assert np.array_equal(got[i].filtered_lines.extent_m, ref.raw_lines.extent_m), (name, i)


def test_bev_view_draws_the_parked_cars_with_the_filtered_lines():
    from linemark.geometry.bev import BevSpec
    from linemark_studio.views_bev import Overlays, render_bev

    spec, schema = BevSpec(), load_schema()
    bev = np.zeros(spec.shape + (3,), np.uint8)
    cars = np.array([[3.0, 4.0], [-2.0, -3.5]])
    col = schema.by_id(4).color
    img = render_bev(bev, spec, schema, Overlays(), cars_m=cars)
    for u, v in spec.ego_to_bev_px(cars).round().astype(int).tolist():
        assert tuple(img[v, u + 3]) == tuple(col) or tuple(img[v - 3, u]) == tuple(col)   # on the diamond
    assert not render_bev(bev, spec, schema, Overlays(filtered=False), cars_m=cars).any()
    # the key points the contact-shadow refinement moved a car from: a white ring there and a line to the car
    cars = np.array([[3.015, 4.005], [-2.0, -3.5]])      # (the first at a pixel centre: u 106, v 199)
    keys = cars.copy()
    keys[0, 1] -= 0.42                                   # the first car was moved 0.42 m out; the second not
    img = render_bev(bev, spec, schema, Overlays(), cars_m=cars, keypoints_m=keys)
    (u0, v0), (u1, v1) = spec.ego_to_bev_px(keys).round().astype(int).tolist()
    grey = (img.min(axis=2) > 150) & (img.max(axis=2) - img.min(axis=2) < 10)   # white, anti-aliased
    (uc, _), = spec.ego_to_bev_px(cars[:1]).round().astype(int).tolist()
    assert grey[v0, u0 + 4] and grey[v0, u0 - 4]                           # on the ring
    assert grey[v0, (u0 + uc) // 2]                                        # on the line between
    assert not grey[v1 - 6: v1 + 7, u1 - 6: u1 + 7].any()                 # an unmoved car: no ring


def test_project_polylines_pieces_match_a_per_polyline_split(tiny_sequence):
    """The vectorised split into visible pieces gives what splitting each polyline on its own gives."""
    from linemark.geometry.ipm import ground_to_pixel
    from linemark_studio.source import SequenceSource
    from linemark_studio.views_fisheye import densify, project_polylines

    src = SequenceSource.open(tiny_sequence)
    polys = [np.array([[-9.0, 2.2], [9.0, 2.2]]), np.array([[-50.0, 0.0], [-40.0, 0.0]]), np.array([[1.0, 1.0]]),
             np.array([[0.5, -8.0], [0.5, 8.0], [6.0, 8.0]]), np.array([[2.0, 3.0], [2.1, 3.0]])]
    for cam in (src.rig[c] for c in ("front", "rear", "left", "right")):
        got = project_polylines(cam, polys, 0.5)
        assert len(got) == len(polys)
        for poly, pieces in zip(polys, got, strict=True):
            d = densify(poly, 0.2)
            q = ground_to_pixel(cam, d) * 0.5
            w, h = cam.image_size[0] * 0.5, cam.image_size[1] * 0.5
            good = np.all(np.isfinite(q), 1) & (q[:, 0] > -w) & (q[:, 0] < 2 * w) & (q[:, 1] > -h) & (q[:, 1] < 2 * h)
            edges = np.flatnonzero(np.diff(np.concatenate([[0], good.astype(np.int8), [0]])))
            ref = [q[a:b] for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= 2]
            assert len(pieces) == len(ref) and all(np.array_equal(a, b) for a, b in zip(pieces, ref, strict=True))

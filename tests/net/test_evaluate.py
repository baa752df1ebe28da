from __future__ import annotations

import numpy as np
import pytest

from linemark.net.evaluate import REGIONS, evaluate_caches, region_masks
from linemark.net.runtime import LineMarkRuntime


@pytest.fixture(scope="module")
def nano_rt(tmp_path_factory):
    torch = pytest.importorskip("torch")
    from linemark.net.export import export_onnx
    from linemark.net.model import build_model
    from linemark.net.registry import get_config
    torch.manual_seed(0)
    p = tmp_path_factory.mktemp("m") / "nano.onnx"
    export_onnx(build_model(get_config("nano")), p, check=False)
    return LineMarkRuntime.load(p)


def test_evaluate_caches_reports_every_metric(nano_rt, fake_cache):
    r = evaluate_caches(nano_rt, [fake_cache], progress=False)
    for k in ("iou_background", "iou_parking", "iou_lane", "iou_median", "ap70", "ar70", "ap50", "ar50"):
        assert k in r and (np.isnan(r[k]) or 0.0 <= r[k] <= 1.0)
    assert r["ar50"] >= r["ar70"]   # a box that overlaps a car by 0.7 overlaps it by 0.5
    assert r["frames"] == len(fake_cache) and r["gt_vehicles"] == 4 * len(fake_cache)
    assert r["sequences"] == 1 and all(abs(r[f"iou_{n}_boot_std"]) < 1e-12 or np.isnan(r[f"iou_{n}_boot_std"])
                                       for n in ("parking", "lane", "median"))   # one sequence: no spread
    two = evaluate_caches(nano_rt, [fake_cache, fake_cache], progress=False)
    assert two["sequences"] == 2 and two["iou_parking"] == pytest.approx(r["iou_parking"])
    assert two["iou_parking_boot_std"] == pytest.approx(0.0, abs=1e-12) or np.isnan(r["iou_parking"])   # two equal ones

    by_region = r["iou_by_region"]
    assert set(by_region) == set(REGIONS)
    for cls in ("parking", "lane", "median"):
        shares = [by_region[name][cls]["label_share"] for name in REGIONS if REGIONS[name][0] == "y"]
        if r[f"iou_{cls}"] == r[f"iou_{cls}"] and sum(shares) > 0:   # the lateral bands hold every label
            assert sum(shares) == pytest.approx(1.0)


def test_region_masks_partition_the_bev_by_ego_distance():
    masks = region_masks((240, 192))   # 18 m x 14.4 m at 7.5 cm/px
    lateral = [m for name, m in masks.items() if REGIONS[name][0] == "y"]
    longitudinal = [m for name, m in masks.items() if REGIONS[name][0] == "x"]
    for group in (lateral, longitudinal):
        assert (np.sum(group, axis=0) == 1).all()   # disjoint and covering
    near_side = masks["|y| < 3 m"]
    assert near_side[:, 96].all() and not near_side[:, 0].any()   # ego centre column in, the border out
    assert near_side[0].sum() == 80                               # 6 m of 7.5 cm columns
    far_front = masks["|x| >= 6 m"]
    assert far_front[0].all() and not far_front[120].any() and far_front.sum() == 2 * 40 * 192


@pytest.mark.realdata
def test_real_sets_stitch_and_infer(nano_rt, realdata, tmp_path):
    from linemark.net.real_frames import infer_real_set, overlay
    folder = sorted(p for p in realdata.iterdir() if p.is_dir())[0]
    images, bev, out = infer_real_set(nano_rt, folder)
    assert bev.shape == (*nano_rt.bev_shape, 3) and out.masks.labels.shape == nano_rt.bev_shape
    assert bev.mean() > 5  # the stitch saw something
    panel = overlay(images, bev, out)
    assert panel.ndim == 3 and panel.shape[2] == 3

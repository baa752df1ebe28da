from __future__ import annotations

import pytest

from linemark.errors import ConfigError
from linemark.net.registry import REGISTRY, NetConfig, get_config


def test_named_configs_exist():
    assert {"paper", "small", "nano"} <= set(REGISTRY)
    p = get_config("paper")
    assert p.fisheye_size == (1280, 960) and p.bev_size == (600, 480)
    assert p.dla_channels == (16, 32, 64, 128, 256, 512) and p.dla_levels == (1, 1, 1, 2, 2, 1)
    assert p.gt_dim == 96 and p.gt_depths == (2, 2, 6, 2) and p.window == 7  # Swin-T sized
    assert get_config("small").fisheye_size == (256, 192) and get_config("small").bev_size == (240, 192)


def test_unknown_config_names_choices():
    with pytest.raises(ConfigError, match="nano"):
        get_config("huge")


def test_dict_round_trip():
    c = get_config("small").with_tasks(("seg",))
    assert NetConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("kw, field", [
    (dict(fisheye_size=(250, 192)), "fisheye_size"), (dict(bev_size=(241, 192)), "bev_size"),
    (dict(fusion="magic"), "fusion"), (dict(fusion="geometry"), "fusion"), (dict(tasks=("seg", "depth")), "tasks"), (dict(gt_depths=(1, 1)), "gt_depths"),
    (dict(seg_fullres="dilated"), "seg_fullres"),
])
def test_invalid_fields_raise(kw, field):
    base = get_config("nano").to_dict()
    base.update(kw)
    with pytest.raises(ConfigError, match=field):
        NetConfig(**base)


def test_registry_module_is_torch_free():
    import subprocess
    import sys
    code = "import sys; sys.modules['torch'] = None; import linemark.net.registry, linemark.net.runtime, linemark.cli"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_weights_fit_across_the_fisheye_input_size_only():
    small, hr = get_config("small"), get_config("small-hr")
    assert hr.fisheye_size == (512, 384) and hr.bev_size == small.bev_size
    assert hr.weights_fit(small) and small.weights_fit(hr) and small.weights_fit(small)
    assert not hr.weights_fit(get_config("small-fine"))            # another BEV size: another graph
    assert not hr.weights_fit(small.with_tasks(("seg",)))          # another set of heads
    from dataclasses import replace
    assert not hr.weights_fit(replace(small, contact_heatmap=True))


def test_weights_of_one_input_size_load_into_the_other():
    torch = pytest.importorskip("torch")
    from linemark.net.model import build_model

    torch.manual_seed(0)
    a = build_model(get_config("nano"))
    from dataclasses import replace
    cfg_b = replace(get_config("nano"), name="nano-hr", fisheye_size=(256, 192))
    assert cfg_b.weights_fit(get_config("nano"))
    b = build_model(cfg_b)
    b.load_state_dict(a.state_dict())                                # every tensor fits
    a.eval(), b.eval()
    with torch.no_grad():
        out = b(torch.rand(4, 3, 192, 256), torch.rand(1, 3, *cfg_b.bev_size))
    assert out["seg"].shape[-2:] == tuple(cfg_b.bev_size)
    assert out["hm"].shape[-2:] == (192 // 4, 256 // 4)            # the views' outputs follow their size

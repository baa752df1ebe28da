from __future__ import annotations

import pytest

from linemark.data.presets import get_preset
from linemark.data.scene import SyntheticScene
from linemark.geometry.bev import BevSpec


@pytest.fixture(scope="session")
def scene_640() -> SyntheticScene:
    """A default-preset scene at 640x480 with the default BEV (built once, ~5 s)."""
    return SyntheticScene(get_preset("default"), 0, 40, (640, 480), BevSpec())


@pytest.fixture(scope="session")
def small_sequence(tmp_path_factory):
    """An 8-frame default sequence at the network's input size (256x192, mask 240x192)."""
    from linemark.data.synth import generate_sequence

    out = tmp_path_factory.mktemp("seq") / "small"
    generate_sequence(out, 8, 5, "default", (256, 192), BevSpec().scaled_to(240, 192), progress=False, workers=1)
    return out

"""The constants table: complete, documented, overridable."""

from __future__ import annotations

import pytest

from linemark.errors import ConfigError
from linemark.profile.platforms import get_platform, parse_overrides


def test_every_constant_is_documented():
    p = get_platform("820a")
    for c in p.table:
        assert c.source and c.what and c.unit
        assert c.confidence in {"high", "medium", "low"}
        assert c.value > 0
    assert len({c.key for c in p.table}) == len(p.table)


def test_public_figures_from_the_issue():
    p = get_platform("820A")
    assert p["gpu_clock_hz"] == 624e6 and p["gpu_alus"] == 256
    assert p["dram_bw_Bps"] == pytest.approx(1866e6 * 16, rel=5e-3)
    assert p["kryo_big_hz"] == 2.15e9 and p["kryo_little_hz"] == 1.59e9
    assert p["paper_detection_ms"] == 27.3 and p["paper_total_ms"] == 45 and p["realtime_budget_ms"] == 60


def test_overrides_and_errors():
    p = get_platform("820a").with_overrides(parse_overrides(["dram_efficiency=0.5"]))
    assert p["dram_efficiency"] == 0.5
    assert next(c for c in p.table if c.key == "dram_efficiency").source == "user override"
    with pytest.raises(ConfigError, match="unknown platform constant 'nope'"):
        get_platform("820a").with_overrides({"nope": 1.0})
    with pytest.raises(ConfigError, match="KEY=NUMBER"):
        parse_overrides(["dram_efficiency"])
    with pytest.raises(ConfigError, match="unknown platform"):
        get_platform("xavier")


def test_markdown_table_has_all_rows():
    p = get_platform("820a")
    md = p.markdown()
    assert md.count("\n") == len(p.table) + 1
    assert "`hvx_clock_hz`" in md

"""The built-in demo sequence: made once into the cache, then reused."""

from __future__ import annotations

import pytest

from linemark.data import demo as demo_mod
from linemark.data.sequence import Sequence


def test_demo_is_generated_once_then_reused(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LINEMARK_CACHE", str(tmp_path))
    path, made = demo_mod.demo_sequence(frames=3, image_size=(160, 120), progress=False)
    assert made and path.is_relative_to(tmp_path) and len(Sequence.open(path)) == 3
    stamp = (path / "images" / "front" / "000000.jpg").stat().st_mtime_ns
    path2, made2 = demo_mod.demo_sequence(frames=3, image_size=(160, 120), progress=False)
    assert path2 == path and not made2
    assert (path / "images" / "front" / "000000.jpg").stat().st_mtime_ns == stamp
    # a damaged cache (unfinished writer) is regenerated
    (path / "sequence.json").write_text((path / "sequence.json").read_text().replace('"complete": true', '"complete": false'))
    assert demo_mod.demo_sequence(frames=3, image_size=(160, 120), progress=False)[1]


def test_demo_cli(tmp_path, monkeypatch, capsys):
    from linemark.cli import main
    from linemark.commands import demo as cmd

    monkeypatch.setenv("LINEMARK_CACHE", str(tmp_path))
    real = demo_mod.demo_sequence
    monkeypatch.setattr(cmd, "demo_sequence", lambda **kw: real(frames=2, image_size=(160, 120), **kw))
    assert main(["demo", "--quiet", "--preview", str(tmp_path / "p.png")]) == 0
    out = capsys.readouterr().out
    assert "generated demo sequence" in out and (tmp_path / "p.png").stat().st_size > 0
    assert main(["demo", "--quiet"]) == 0
    assert "reusing demo sequence" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["DEMO_FRAMES", "DEMO_SIZE"])
def test_demo_defaults_are_small(name):
    assert {"DEMO_FRAMES": demo_mod.DEMO_FRAMES <= 100, "DEMO_SIZE": demo_mod.DEMO_SIZE[0] <= 640}[name]
